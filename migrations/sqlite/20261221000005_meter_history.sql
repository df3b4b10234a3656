-- A building's meter history: one row per interval of heat-pump electricity (and what else the
-- house measured over it), upserted by its start. The state samples at an instant are the
-- `measurements`. Times are RFC 3339 UTC with milliseconds (they sort as time).
CREATE TABLE meter_intervals (
    owner TEXT NOT NULL,
    building_id TEXT NOT NULL REFERENCES buildings(id),
    start_at TEXT NOT NULL,
    interval_s INTEGER NOT NULL,
    electricity_kwh REAL NOT NULL,
    indoor_c REAL,
    outdoor_c REAL,
    tank_c REAL,
    supply_c REAL,
    heat_kwh REAL,
    received_at TEXT NOT NULL,
    PRIMARY KEY (owner, building_id, start_at)
) WITHOUT ROWID;
