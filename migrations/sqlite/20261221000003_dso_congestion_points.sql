-- The congestion points a DSO participant may send FlexRequests for (a JSON array of UFTP
-- EntityAddresses, set by the installation operator): a DSO's request for any other point is
-- refused as Invalid Congestion Point.
ALTER TABLE participants ADD COLUMN congestion_points TEXT NOT NULL DEFAULT '[]';
