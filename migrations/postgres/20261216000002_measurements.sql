-- Measurements of the real houses: the twin of a day starts from the latest one before it.
CREATE TABLE measurements (
    id TEXT PRIMARY KEY NOT NULL,
    owner TEXT NOT NULL,
    building_id TEXT NOT NULL REFERENCES buildings(id),
    measured_at TEXT NOT NULL,     -- RFC 3339 UTC with milliseconds (sorts as time)
    indoor_c DOUBLE PRECISION NOT NULL,
    tank_c DOUBLE PRECISION NOT NULL,
    power_w DOUBLE PRECISION,
    created_at TEXT NOT NULL
);
CREATE INDEX measurements_latest ON measurements (owner, building_id, measured_at);
