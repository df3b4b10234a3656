-- A sender's MessageID is unique per account, not across the installation: two accounts whose
-- requests carry the same (sender, MessageID) are two requests, and neither learns of the other.
-- SQLite cannot drop a table constraint, so the table is rebuilt (migrations run on a connection of their own
-- without foreign-key enforcement, so that the copy can replace the table: `Store::open`).
CREATE TABLE flex_requests_rebuilt (
    id TEXT PRIMARY KEY NOT NULL,
    sender TEXT NOT NULL,
    message_id TEXT NOT NULL,
    building_id TEXT NOT NULL REFERENCES buildings(id),
    request TEXT NOT NULL,
    answer TEXT NOT NULL,
    result TEXT NOT NULL CHECK (result IN ('Accepted', 'Rejected')),
    created_at TEXT NOT NULL,
    owner TEXT NOT NULL DEFAULT 'local',
    UNIQUE (owner, sender, message_id)
);
INSERT INTO flex_requests_rebuilt
    (id, sender, message_id, building_id, request, answer, result, created_at, owner)
    SELECT id, sender, message_id, building_id, request, answer, result, created_at, owner
    FROM flex_requests;
DROP TABLE flex_requests;
ALTER TABLE flex_requests_rebuilt RENAME TO flex_requests;
