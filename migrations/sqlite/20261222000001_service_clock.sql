-- The service clock of `heatflex serve --clock-start T --clock-speed K`, anchored once: every
-- process started with the same T and K (a restart, a replica) reads the same time.
CREATE TABLE service_clock (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    requested_start TEXT NOT NULL,  -- T as asked (RFC 3339 UTC with milliseconds)
    speed DOUBLE PRECISION NOT NULL,
    real_anchor TEXT NOT NULL,      -- the system instant at which the clock read T
    updated_at TEXT NOT NULL
);
