-- Native UFTP: the participants heatflex trades with, and every message received or sent.
CREATE TABLE participants (
    domain TEXT NOT NULL,
    role TEXT NOT NULL CHECK (role IN ('AGR', 'CRO', 'DSO')),
    public_key TEXT NOT NULL,      -- base64 Ed25519 public key (32 bytes)
    endpoint TEXT NOT NULL,        -- URL their messages are POSTed to
    created_at TEXT NOT NULL,
    updated_at TEXT NOT NULL,
    PRIMARY KEY (domain, role)
);

CREATE TABLE uftp_messages (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    direction TEXT NOT NULL CHECK (direction IN ('in', 'out')),
    peer_domain TEXT NOT NULL,
    peer_role TEXT NOT NULL,
    message_type TEXT NOT NULL,
    message_id TEXT NOT NULL,
    conversation_id TEXT NOT NULL,
    reference_message_id TEXT,     -- the message this one answers or refers to
    record_id TEXT,                -- heatflex's record: D-prognosis, offer or order id
    congestion_point TEXT,         -- of flex messages
    period TEXT,
    isp_duration TEXT,
    xml TEXT NOT NULL,             -- the inner payload exactly as signed
    -- in: received, processed; out: pending, delivered, failed
    status TEXT NOT NULL CHECK (status IN ('received', 'processed', 'pending', 'delivered', 'failed')),
    result TEXT,                   -- in: our answer; out: the peer's answer
    rejection_reason TEXT,
    attempts INTEGER NOT NULL DEFAULT 0,
    next_attempt_at TEXT,
    last_error TEXT,
    created_at TEXT NOT NULL,
    delivered_at TEXT,
    UNIQUE (direction, peer_domain, message_id)
);
CREATE INDEX uftp_messages_outbox ON uftp_messages (direction, status, peer_domain, seq);
CREATE INDEX uftp_messages_conversation ON uftp_messages (conversation_id);
