-- Every record belongs to an owner (the aggregator account that registered the building; until
-- accounts exist, the local account `local`), and work items are taken by claim-with-lease: a
-- worker holds a job or a peer's outbox until `lease_until`, renews it while working, and another
-- worker (a restarted or second replica) takes it over once the lease has expired.
ALTER TABLE buildings ADD COLUMN owner TEXT NOT NULL DEFAULT 'local';
ALTER TABLE d_prognoses ADD COLUMN owner TEXT NOT NULL DEFAULT 'local';
ALTER TABLE flex_requests ADD COLUMN owner TEXT NOT NULL DEFAULT 'local';
ALTER TABLE flex_offers ADD COLUMN owner TEXT NOT NULL DEFAULT 'local';
ALTER TABLE flex_orders ADD COLUMN owner TEXT NOT NULL DEFAULT 'local';
ALTER TABLE evaluations ADD COLUMN owner TEXT NOT NULL DEFAULT 'local';
CREATE INDEX buildings_owner ON buildings (owner, seq);

ALTER TABLE evaluations ADD COLUMN lease_owner TEXT;
ALTER TABLE evaluations ADD COLUMN lease_until TEXT;
ALTER TABLE evaluations ADD COLUMN attempts INTEGER NOT NULL DEFAULT 0;
CREATE INDEX evaluations_claim ON evaluations (status, created_at);

-- The outbox is claimed per peer, so that each peer's messages leave in order.
CREATE TABLE outbox_leases (
    peer_domain TEXT PRIMARY KEY NOT NULL,
    lease_owner TEXT NOT NULL,
    lease_until TEXT NOT NULL
);
