-- A received message is processed under a lease, like jobs and the outbox: the replica that
-- received it holds it while it works on it; once the lease has expired (that replica died)
-- another replica takes it over (processing again is safe: requests, orders and replies are
-- unique by MessageID).
ALTER TABLE uftp_messages ADD COLUMN lease_owner TEXT;
ALTER TABLE uftp_messages ADD COLUMN lease_until TEXT;
