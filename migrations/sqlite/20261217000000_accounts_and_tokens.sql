-- Aggregator accounts and their API tokens. A token is stored only as the SHA-256 of its secret
-- (hex); `scope` is read, write, admin or metrics. `local` is the account every record made before
-- accounts existed belongs to.
CREATE TABLE accounts (
    name TEXT PRIMARY KEY,
    created_at TEXT NOT NULL
);
INSERT INTO accounts (name, created_at) VALUES ('local', strftime('%Y-%m-%dT%H:%M:%fZ', 'now'));

CREATE TABLE api_tokens (
    id TEXT PRIMARY KEY,
    account TEXT NOT NULL REFERENCES accounts (name),
    scope TEXT NOT NULL CHECK (scope IN ('read', 'write', 'admin', 'metrics')),
    label TEXT NOT NULL DEFAULT '',
    sha256 TEXT NOT NULL UNIQUE,
    created_at TEXT NOT NULL,
    revoked_at TEXT
);
CREATE INDEX api_tokens_by_account ON api_tokens (account, created_at);

-- The key that signs short-lived links to pictures and files (one row, made on first start and
-- shared by every process on the database).
CREATE TABLE link_keys (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    key BLOB NOT NULL
);
