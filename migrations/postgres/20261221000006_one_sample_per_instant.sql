-- A building has one state sample per instant: a sample sent again (a gateway retrying its
-- telemetry, a corrected reading) replaces the stored one. Of the copies stored before, the
-- last written stays.
DELETE FROM measurements a USING measurements b
    WHERE a.owner = b.owner AND a.building_id = b.building_id AND a.measured_at = b.measured_at
      AND a.ctid < b.ctid;
DROP INDEX measurements_latest;
CREATE UNIQUE INDEX measurements_latest ON measurements (owner, building_id, measured_at);
