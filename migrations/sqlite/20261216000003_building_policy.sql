-- A building's chosen policy (NULL: the service's default flexibility policy) and the comfort band
-- its household accepts while it delivers flexibility (°C).
ALTER TABLE buildings ADD COLUMN policy TEXT;
ALTER TABLE buildings ADD COLUMN comfort_min_c REAL NOT NULL DEFAULT 20.0;
ALTER TABLE buildings ADD COLUMN comfort_max_c REAL NOT NULL DEFAULT 22.0;
CREATE INDEX buildings_by_congestion_point ON buildings (owner, congestion_point, seq);
CREATE INDEX d_prognoses_by_day ON d_prognoses (owner, building_id, period, isp_duration, created_at);
