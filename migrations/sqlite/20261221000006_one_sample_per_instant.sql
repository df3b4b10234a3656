-- A building has one state sample per instant: a sample sent again (a gateway retrying its
-- telemetry, a corrected reading) replaces the stored one. Of the copies stored before, the
-- last written stays.
DELETE FROM measurements WHERE rowid NOT IN (
    SELECT MAX(rowid) FROM measurements GROUP BY owner, building_id, measured_at
);
DROP INDEX measurements_latest;
CREATE UNIQUE INDEX measurements_latest ON measurements (owner, building_id, measured_at);
