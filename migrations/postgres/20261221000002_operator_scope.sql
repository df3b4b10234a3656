-- The installation operator's scope: the participant registry and the installation-wide UFTP
-- log, which an account's `admin` no longer reaches. The first start's token (account `local`,
-- made before this scope existed) becomes the operator's.
ALTER TABLE api_tokens DROP CONSTRAINT api_tokens_scope_check;
ALTER TABLE api_tokens ADD CONSTRAINT api_tokens_scope_check
    CHECK (scope IN ('read', 'write', 'admin', 'metrics', 'operator'));
UPDATE api_tokens SET scope = 'operator'
    WHERE account = 'local' AND scope = 'admin' AND label = 'made at first start';
