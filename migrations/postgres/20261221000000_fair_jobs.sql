-- When a job was last claimed by a worker: jobs are claimed round-robin by account, the
-- account served longest ago first, instead of first-in-first-out across all accounts.
ALTER TABLE evaluations ADD COLUMN claimed_at TEXT;
