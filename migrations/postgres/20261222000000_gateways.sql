-- Gateways of real houses (docs/api.md, "Dispatch"). A `gateway` token is bound to one building:
-- it may only exchange telemetry and instructions for it.
ALTER TABLE api_tokens ADD COLUMN building_id TEXT;
ALTER TABLE api_tokens DROP CONSTRAINT api_tokens_scope_check;
ALTER TABLE api_tokens ADD CONSTRAINT api_tokens_scope_check
    CHECK (scope IN ('read', 'write', 'admin', 'metrics', 'operator', 'gateway'));
ALTER TABLE api_tokens ADD CONSTRAINT api_tokens_gateway_building
    CHECK ((scope = 'gateway') = (building_id IS NOT NULL));

-- What a building's gateway accepts (one registration per building, replaced by a new PUT).
CREATE TABLE gateways (
    owner TEXT NOT NULL,
    building_id TEXT NOT NULL REFERENCES buildings (id),
    registration TEXT NOT NULL,
    updated_at TEXT NOT NULL,
    PRIMARY KEY (owner, building_id)
);

-- Telemetry is stored as state samples: what else a gateway reports with them.
ALTER TABLE measurements ADD COLUMN outdoor_c DOUBLE PRECISION;
ALTER TABLE measurements ADD COLUMN mode TEXT;
ALTER TABLE measurements ADD COLUMN applied TEXT;

-- An ordered option, per building: what to run and when (written with the order).
CREATE TABLE order_dispatch (
    owner TEXT NOT NULL,
    order_id TEXT NOT NULL REFERENCES flex_orders (id),
    building_id TEXT NOT NULL,
    starts_at TEXT NOT NULL,
    ends_at TEXT NOT NULL,
    dispatch TEXT NOT NULL,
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
