-- heatflex's store on PostgreSQL: the same tables and columns as the SQLite migrations of the same
-- version (a test compares the two schemas), with PostgreSQL's types: TEXT for text and JSON bodies
-- (times are RFC 3339 UTC text with milliseconds, which sorts as time), BIGINT for integers, DOUBLE
-- PRECISION for reals, BYTEA for blobs.
CREATE TABLE buildings (
    id TEXT PRIMARY KEY NOT NULL,
    name TEXT NOT NULL,
    congestion_point TEXT NOT NULL,
    time_zone TEXT NOT NULL,
    parameters TEXT NOT NULL,
    overrides TEXT NOT NULL,
    created_at TEXT NOT NULL,
    seq BIGINT NOT NULL UNIQUE
);
-- Insertion order: concurrent writers draw from a sequence (SQLite's writers take turns and use
-- MAX(seq) + 1).
CREATE SEQUENCE buildings_seq;

CREATE TABLE d_prognoses (
    id TEXT PRIMARY KEY NOT NULL,
    building_id TEXT NOT NULL REFERENCES buildings(id),
    period TEXT NOT NULL,
    isp_duration TEXT NOT NULL,
    time_zone TEXT NOT NULL,
    source TEXT NOT NULL CHECK (source IN ('generated', 'aggregator')),
    policy TEXT,
    body TEXT NOT NULL,
    created_at TEXT NOT NULL
);

CREATE TABLE flex_requests (
    id TEXT PRIMARY KEY NOT NULL,
    sender TEXT NOT NULL,
    message_id TEXT NOT NULL,
    building_id TEXT NOT NULL REFERENCES buildings(id),
    request TEXT NOT NULL,
    answer TEXT NOT NULL,
    result TEXT NOT NULL CHECK (result IN ('Accepted', 'Rejected')),
    created_at TEXT NOT NULL,
    UNIQUE (sender, message_id)
);

CREATE TABLE flex_offers (
    id TEXT PRIMARY KEY NOT NULL,
    flex_request_id TEXT NOT NULL REFERENCES flex_requests(id),
    d_prognosis_id TEXT NOT NULL REFERENCES d_prognoses(id),
    expiration_date_time TEXT NOT NULL,
    body TEXT NOT NULL,
    created_at TEXT NOT NULL
);

CREATE TABLE flex_orders (
    id TEXT PRIMARY KEY NOT NULL,
    flex_offer_id TEXT NOT NULL UNIQUE REFERENCES flex_offers(id),
    option_reference TEXT NOT NULL,
    order_reference TEXT NOT NULL,
    activation_factor DOUBLE PRECISION NOT NULL,
    body TEXT NOT NULL,
    created_at TEXT NOT NULL
);
