-- Gateways of real houses (docs/api.md, "Dispatch"). A `gateway` token is bound to one building:
-- it may only exchange telemetry and instructions for it. SQLite cannot change a CHECK
-- constraint, so the token table is rebuilt (migrations run without foreign-key enforcement).
CREATE TABLE api_tokens_rebuilt (
    id TEXT PRIMARY KEY,
    account TEXT NOT NULL REFERENCES accounts (name),
    scope TEXT NOT NULL
        CHECK (scope IN ('read', 'write', 'admin', 'metrics', 'operator', 'gateway')),
    label TEXT NOT NULL DEFAULT '',
    sha256 TEXT NOT NULL UNIQUE,
    created_at TEXT NOT NULL,
    revoked_at TEXT,
    building_id TEXT,
    CHECK ((scope = 'gateway') = (building_id IS NOT NULL))
);
INSERT INTO api_tokens_rebuilt (id, account, scope, label, sha256, created_at, revoked_at)
    SELECT id, account, scope, label, sha256, created_at, revoked_at FROM api_tokens;
DROP TABLE api_tokens;
ALTER TABLE api_tokens_rebuilt RENAME TO api_tokens;
CREATE INDEX api_tokens_by_account ON api_tokens (account, created_at);

-- What a building's gateway accepts (one registration per building, replaced by a new PUT).
CREATE TABLE gateways (
    owner TEXT NOT NULL,
    building_id TEXT NOT NULL REFERENCES buildings (id),
    registration TEXT NOT NULL,   -- JSON: forms, timers, comfort band
    updated_at TEXT NOT NULL,
    PRIMARY KEY (owner, building_id)
);

-- Telemetry is stored as state samples: what else a gateway reports with them.
ALTER TABLE measurements ADD COLUMN outdoor_c REAL;
ALTER TABLE measurements ADD COLUMN mode TEXT;
ALTER TABLE measurements ADD COLUMN applied TEXT;   -- JSON, what the house applied

-- An ordered option, per building: what to run and when (written with the order).
CREATE TABLE order_dispatch (
    owner TEXT NOT NULL,
    order_id TEXT NOT NULL REFERENCES flex_orders (id),
    building_id TEXT NOT NULL,
    starts_at TEXT NOT NULL,      -- RFC 3339 UTC with milliseconds
    ends_at TEXT NOT NULL,
    dispatch TEXT NOT NULL,       -- JSON (domain::dispatch::OptionDispatch)
    PRIMARY KEY (order_id, building_id)
);
CREATE INDEX order_dispatch_by_building ON order_dispatch (owner, building_id, ends_at);

-- The status a gateway reported for an instruction (one row per instruction, the latest).
CREATE TABLE instruction_statuses (
    owner TEXT NOT NULL,
    building_id TEXT NOT NULL,
    instruction_id TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('ACCEPTED', 'REJECTED', 'STARTED', 'SUCCEEDED', 'ABORTED')),
    reason TEXT,
    reported_at TEXT NOT NULL,
    PRIMARY KEY (owner, building_id, instruction_id)
);
