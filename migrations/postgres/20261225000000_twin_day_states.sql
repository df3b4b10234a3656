-- A twin's persisted day starts: the simulated plant's whole state at a local day's start for one
-- building, policy and set of what the warm-up reads (`key_digest`, SHA-256 of the twin cache's
-- key). The next day's warm-up starts from the latest of them for the same house (`house_digest`:
-- parameters, bidding zone, weather location, policy), so replicas on one database agree. The
-- first writer of a key wins; rows older than a week before the newest day are pruned.
CREATE TABLE twin_day_states (
    key_digest TEXT NOT NULL,
    owner TEXT NOT NULL,
    building_id TEXT NOT NULL,
    house_digest TEXT NOT NULL,
    day_start_s BIGINT NOT NULL,    -- simulation seconds of the day's start (the state's clock)
    local_date TEXT NOT NULL,       -- YYYY-MM-DD, the building's local day
    measurement_id TEXT,            -- the measurement the warm-up put in, if any
    state TEXT NOT NULL,            -- the plant's state bytes, base64
    created_at TEXT NOT NULL,
    PRIMARY KEY (owner, key_digest)
);
CREATE INDEX twin_day_states_by_house ON twin_day_states (owner, building_id, house_digest, day_start_s);
