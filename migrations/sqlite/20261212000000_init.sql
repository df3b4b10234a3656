-- heatflex's store: everything received and computed, JSON bodies as text.
CREATE TABLE buildings (
    id TEXT PRIMARY KEY NOT NULL,
    name TEXT NOT NULL,
    congestion_point TEXT NOT NULL,
    time_zone TEXT NOT NULL,
    parameters TEXT NOT NULL,      -- all house parameters (JSON object)
    overrides TEXT NOT NULL,       -- the ones the client set (JSON object)
    created_at TEXT NOT NULL,
    seq INTEGER NOT NULL UNIQUE    -- insertion order for pagination
);

CREATE TABLE d_prognoses (
    id TEXT PRIMARY KEY NOT NULL,
    building_id TEXT NOT NULL REFERENCES buildings(id),
    period TEXT NOT NULL,
    isp_duration TEXT NOT NULL,
    time_zone TEXT NOT NULL,
    source TEXT NOT NULL CHECK (source IN ('generated', 'aggregator')),
    policy TEXT,
    body TEXT NOT NULL,            -- the D-prognosis as the API returns it (JSON)
    created_at TEXT NOT NULL
);

CREATE TABLE flex_requests (
    id TEXT PRIMARY KEY NOT NULL,
    sender TEXT NOT NULL,
    message_id TEXT NOT NULL,
    building_id TEXT NOT NULL REFERENCES buildings(id),
    request TEXT NOT NULL,         -- the request as received (canonical JSON)
    answer TEXT NOT NULL,          -- the API's answer (JSON)
    result TEXT NOT NULL CHECK (result IN ('Accepted', 'Rejected')),
    created_at TEXT NOT NULL,
    UNIQUE (sender, message_id)
);

CREATE TABLE flex_offers (
    id TEXT PRIMARY KEY NOT NULL,
    flex_request_id TEXT NOT NULL REFERENCES flex_requests(id),
    d_prognosis_id TEXT NOT NULL REFERENCES d_prognoses(id),
    expiration_date_time TEXT NOT NULL,
    body TEXT NOT NULL,            -- the offer with options and trade-offs (JSON)
    created_at TEXT NOT NULL
);

CREATE TABLE flex_orders (
    id TEXT PRIMARY KEY NOT NULL,
    flex_offer_id TEXT NOT NULL UNIQUE REFERENCES flex_offers(id),
    option_reference TEXT NOT NULL,
    order_reference TEXT NOT NULL,
    activation_factor REAL NOT NULL,
    body TEXT NOT NULL,
    created_at TEXT NOT NULL
);
