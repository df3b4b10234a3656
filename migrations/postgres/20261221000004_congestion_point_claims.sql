-- Which account a congestion point belongs to, as the installation operator assigned it: an
-- account registers buildings only on points assigned to it (the operator's own registrations
-- assign a free point to its account). The points that already have buildings stay with the
-- account whose buildings they are.
CREATE TABLE congestion_point_claims (
    congestion_point TEXT PRIMARY KEY NOT NULL,
    owner TEXT NOT NULL,
    assigned_at TEXT NOT NULL
);
INSERT INTO congestion_point_claims (congestion_point, owner, assigned_at)
    SELECT congestion_point, MIN(owner), MIN(created_at) FROM buildings GROUP BY congestion_point;
