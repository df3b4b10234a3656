-- D-prognoses get an insertion number like buildings have (ties of created_at go to the later one).
ALTER TABLE d_prognoses ADD COLUMN seq BIGINT;
CREATE SEQUENCE d_prognoses_seq;
