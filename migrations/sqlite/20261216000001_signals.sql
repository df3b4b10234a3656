-- Prices and CO₂ intensities an aggregator submits per local day of a bidding zone, and the zone
-- each building's household buys in.
ALTER TABLE buildings ADD COLUMN bidding_zone TEXT NOT NULL DEFAULT 'SE3';

CREATE TABLE signals (
    owner TEXT NOT NULL,
    zone TEXT NOT NULL,
    date TEXT NOT NULL,            -- local day of the zone (YYYY-MM-DD)
    price_sek_per_kwh TEXT NOT NULL, -- JSON array, one value per hour from local midnight
    co2_g_per_kwh TEXT,            -- JSON array or NULL (the reference intensities are used)
    created_at TEXT NOT NULL,
    updated_at TEXT NOT NULL,
    PRIMARY KEY (owner, zone, date)
);
