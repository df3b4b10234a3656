-- A portfolio evaluation's shards: consecutive runs of its buildings. The worker that holds the
-- job splits it; any worker of any replica claims a shard under a lease (renewed while it runs,
-- taken over when it runs out) and stores its rows; the job's holder merges them in order once
-- every shard is done.
CREATE TABLE evaluation_shards (
    evaluation_id TEXT NOT NULL REFERENCES evaluations(id) ON DELETE CASCADE,
    shard INTEGER NOT NULL,
    first_building INTEGER NOT NULL,   -- index into the spec's buildings
    buildings INTEGER NOT NULL,
    status TEXT NOT NULL,              -- queued, running, done, failed
    attempts INTEGER NOT NULL DEFAULT 0,
    lease_owner TEXT,
    lease_until TEXT,
    rows TEXT,                         -- the shard's portfolio rows (JSON), once done
    error TEXT,                        -- why it failed (the job then fails with it)
    updated_at TEXT NOT NULL,
    PRIMARY KEY (evaluation_id, shard)
);
CREATE INDEX evaluation_shards_open ON evaluation_shards (status, lease_until);
