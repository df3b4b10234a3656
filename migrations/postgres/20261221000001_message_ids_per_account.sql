-- A sender's MessageID is unique per account, not across the installation: two accounts whose
-- requests carry the same (sender, MessageID) are two requests, and neither learns of the other.
ALTER TABLE flex_requests DROP CONSTRAINT flex_requests_sender_message_id_key;
ALTER TABLE flex_requests ADD CONSTRAINT flex_requests_owner_sender_message_id_key
    UNIQUE (owner, sender, message_id);
