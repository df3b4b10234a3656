-- A new record's `seq` is the table's highest plus one on SQLite (`Store::next_seq`): without an
-- index on it each insert read the whole table, so registering a fleet or making a point's
-- D-prognoses cost time in the square of the table's rows (3 ms an insert at 5,000 prognoses).
CREATE INDEX d_prognoses_by_seq ON d_prognoses (seq);
CREATE INDEX buildings_by_seq ON buildings (seq);
