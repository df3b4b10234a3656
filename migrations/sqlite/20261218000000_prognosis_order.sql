-- D-prognoses get an insertion number like buildings have, so that "newest first" does not rest on
-- SQLite's rowid (PostgreSQL has none): ties of created_at (same millisecond) go to the later one.
ALTER TABLE d_prognoses ADD COLUMN seq INTEGER;
UPDATE d_prognoses SET seq = rowid;
