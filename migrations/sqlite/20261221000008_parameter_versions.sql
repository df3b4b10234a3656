-- Every parameter set a building has had: the one it was registered with (written when a
-- calibration is first applied) and each applied calibration's, numbered from 1.
CREATE TABLE building_parameter_versions (
    owner TEXT NOT NULL,
    building_id TEXT NOT NULL REFERENCES buildings(id),
    version INTEGER NOT NULL,
    parameters TEXT NOT NULL,      -- every house parameter (JSON object)
    source TEXT NOT NULL,          -- `registration` or `calibration <id>`
    created_at TEXT NOT NULL,
    PRIMARY KEY (building_id, version)
);
