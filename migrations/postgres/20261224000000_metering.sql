-- UFTP Metering: a building's metering point id (an 18-digit GSRN; unique within an account),
-- and each Metering message sent per DSO, metering point and day, one row per revision. A new
-- revision goes out when the day's metered values (their digest) change after a correction.
ALTER TABLE buildings ADD COLUMN ean TEXT;
CREATE UNIQUE INDEX buildings_by_ean ON buildings (owner, ean);

CREATE TABLE metering_sent (
    dso_domain TEXT NOT NULL,
    owner TEXT NOT NULL,
    building_id TEXT NOT NULL,
    ean TEXT NOT NULL,
    period TEXT NOT NULL,          -- the local day, YYYY-MM-DD
    revision BIGINT NOT NULL,
    digest TEXT NOT NULL,          -- SHA-256 of the message's profile values
    message_id TEXT NOT NULL,
    created_at TEXT NOT NULL,
    PRIMARY KEY (dso_domain, ean, period, revision)
);
CREATE INDEX metering_sent_by_building ON metering_sent (owner, building_id, period);
