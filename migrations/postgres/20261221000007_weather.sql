-- Weather an account submits per local day of a location, as forecast and as observed (both
-- kept), the locations themselves, and the location each building's twin reads.
ALTER TABLE buildings ADD COLUMN weather_location TEXT NOT NULL DEFAULT 'stockholm-arlanda';

CREATE TABLE weather_locations (
    owner TEXT NOT NULL,
    name TEXT NOT NULL,
    latitude_deg DOUBLE PRECISION NOT NULL,
    longitude_deg DOUBLE PRECISION NOT NULL,
    time_zone TEXT NOT NULL,
    created_at TEXT NOT NULL,
    updated_at TEXT NOT NULL,
    PRIMARY KEY (owner, name)
);

CREATE TABLE weather_days (
    owner TEXT NOT NULL,
    location TEXT NOT NULL,
    date TEXT NOT NULL,            -- local day of the location (YYYY-MM-DD)
    kind TEXT NOT NULL CHECK (kind IN ('forecast', 'observed')),
    hours TEXT NOT NULL,           -- JSON: outdoor_c, ghi_w_m2 and optional dni_w_m2, dhi_w_m2
    created_at TEXT NOT NULL,
    updated_at TEXT NOT NULL,
    PRIMARY KEY (owner, location, date, kind)
);
