-- What each served plan expected of each of its steps (the last plan served for a step wins):
-- an order's delivery compares the house's measured power with it.
CREATE TABLE served_instructions (
    owner TEXT NOT NULL,
    building_id TEXT NOT NULL,
    instruction_id TEXT NOT NULL,
    execution_time TEXT NOT NULL,   -- RFC 3339 UTC with milliseconds
    expected_power_w DOUBLE PRECISION NOT NULL,
    served_at TEXT NOT NULL,
    PRIMARY KEY (owner, building_id, instruction_id)
);
