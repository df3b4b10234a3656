-- The installation operator's scope: the participant registry and the installation-wide UFTP
-- log, which an account's `admin` no longer reaches. The first start's token (account `local`,
-- made before this scope existed) becomes the operator's. SQLite cannot change a CHECK
-- constraint, so the table is rebuilt
-- (migrations run on a connection without foreign-key enforcement: `Store::open`).
CREATE TABLE api_tokens_rebuilt (
    id TEXT PRIMARY KEY,
    account TEXT NOT NULL REFERENCES accounts (name),
    scope TEXT NOT NULL CHECK (scope IN ('read', 'write', 'admin', 'metrics', 'operator')),
    label TEXT NOT NULL DEFAULT '',
    sha256 TEXT NOT NULL UNIQUE,
    created_at TEXT NOT NULL,
    revoked_at TEXT
);
INSERT INTO api_tokens_rebuilt (id, account, scope, label, sha256, created_at, revoked_at)
    SELECT id, account, scope, label, sha256, created_at, revoked_at FROM api_tokens;
DROP TABLE api_tokens;
ALTER TABLE api_tokens_rebuilt RENAME TO api_tokens;
CREATE INDEX api_tokens_by_account ON api_tokens (account, created_at);
UPDATE api_tokens SET scope = 'operator'
    WHERE account = 'local' AND scope = 'admin' AND label = 'made at first start';
