-- The day-ahead run. A DSO participant keeps the time zone and ISP length of its market, in
-- which its day-ahead D-Prognoses are made (`--day-ahead-at HH:MM` is a local time there).
-- Each run is one row per DSO, congestion point and local day: the first replica that finds a
-- point due inserts it, and any replica claims it under a lease (renewed while it works, taken
-- over when it runs out), so every point's D-Prognosis is made and sent once across replicas.
ALTER TABLE participants ADD COLUMN time_zone TEXT NOT NULL DEFAULT 'Europe/Stockholm';
ALTER TABLE participants ADD COLUMN isp_duration TEXT NOT NULL DEFAULT 'PT15M';

CREATE TABLE day_ahead_shards (
    dso_domain TEXT NOT NULL,
    congestion_point TEXT NOT NULL,
    period TEXT NOT NULL,              -- YYYY-MM-DD, the DSO's local day the D-Prognosis is for
    time_zone TEXT NOT NULL,
    isp_duration TEXT NOT NULL,
    status TEXT NOT NULL,              -- queued, running, sent, skipped, failed
    attempts INTEGER NOT NULL DEFAULT 0,
    lease_owner TEXT,
    lease_until TEXT,
    prognosis_id TEXT,                 -- the point's summed D-prognosis
    message_id TEXT,                   -- the D-Prognosis message that carried it
    detail TEXT,                       -- why a point was skipped or failed
    created_at TEXT NOT NULL,
    updated_at TEXT NOT NULL,
    PRIMARY KEY (dso_domain, congestion_point, period)
);
CREATE INDEX day_ahead_shards_open ON day_ahead_shards (status, lease_until);
