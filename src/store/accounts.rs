//! Accounts, API tokens (by the SHA-256 of their secret) and the link-signing key.

use sqlx::Row;
use sqlx::any::AnyRow;

use super::{Accounts, Store, StoreError, StoreResult, decode_error, now};
use crate::domain::Owner;
use crate::domain::access::{ApiToken, LinkKey, Scope};

impl<'r> sqlx::FromRow<'r, AnyRow> for ApiToken {
    fn from_row(r: &'r AnyRow) -> Result<Self, StoreError> {
        Ok(Self {
            id: r.try_get("id")?,
            account: Owner::parse(r.try_get("account")?).map_err(decode_error)?,
            scope: Scope::parse(r.try_get("scope")?).map_err(decode_error)?,
            label: r.try_get("label")?,
            created_at: r.try_get("created_at")?,
            revoked_at: r.try_get("revoked_at")?,
            building: r.try_get("building_id")?,
        })
    }
}

#[async_trait::async_trait]
impl Accounts for Store {
    async fn create_account(&self, name: &Owner) -> StoreResult<bool> {
        let created = sqlx::query(
            "INSERT INTO accounts (name, created_at) VALUES ($1, $2) ON CONFLICT (name) DO NOTHING",
        )
        .bind(name.as_str())
        .bind(now())
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(created == 1)
    }

    async fn accounts(&self) -> StoreResult<Vec<(Owner, String)>> {
        sqlx::query("SELECT name, created_at FROM accounts ORDER BY name")
            .fetch_all(&self.pool)
            .await?
            .iter()
            .map(|r| {
                Ok((
                    Owner::parse(r.try_get("name")?).map_err(decode_error)?,
                    r.try_get("created_at")?,
                ))
            })
            .collect()
    }

    async fn insert_token(&self, token: &ApiToken, digest: &str) -> StoreResult<bool> {
        // Nothing is written for an account that does not exist, nor for a building that is not
        // the account's.
        let inserted = sqlx::query(
            "INSERT INTO api_tokens (id, account, scope, label, sha256, created_at, building_id)
             SELECT $1, $2, $3, $4, $5, $6, $8
             WHERE EXISTS (SELECT 1 FROM accounts WHERE name = $7)
               AND ($8 IS NULL
                    OR EXISTS (SELECT 1 FROM buildings WHERE id = $8 AND owner = $7))",
        )
        .bind(&token.id)
        .bind(token.account.as_str())
        .bind(token.scope.as_str())
        .bind(&token.label)
        .bind(digest)
        .bind(&token.created_at)
        .bind(token.account.as_str())
        .bind(token.building.as_deref())
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(inserted == 1)
    }

    async fn token_by_digest(&self, digest: &str) -> StoreResult<Option<ApiToken>> {
        sqlx::query_as("SELECT * FROM api_tokens WHERE sha256 = $1 AND revoked_at IS NULL")
            .bind(digest)
            .fetch_optional(&self.pool)
            .await
    }

    async fn tokens(&self, account: Option<&Owner>) -> StoreResult<Vec<ApiToken>> {
        sqlx::query_as(
            "SELECT * FROM api_tokens WHERE $1 IS NULL OR account = $1 ORDER BY created_at, id",
        )
        .bind(account.map(Owner::as_str))
        .fetch_all(&self.pool)
        .await
    }

    async fn revoke_token(&self, id: &str) -> StoreResult<bool> {
        let revoked = sqlx::query(
            "UPDATE api_tokens SET revoked_at = $1 WHERE id = $2 AND revoked_at IS NULL",
        )
        .bind(now())
        .bind(id)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(revoked == 1)
    }

    async fn token_count(&self) -> StoreResult<i64> {
        sqlx::query_scalar("SELECT COUNT(*) FROM api_tokens")
            .fetch_one(&self.pool)
            .await
    }

    async fn link_key(&self) -> StoreResult<LinkKey> {
        // The first process to ask makes the key; every later one (and every replica) reads it.
        sqlx::query("INSERT INTO link_keys (id, key) VALUES (1, $1) ON CONFLICT (id) DO NOTHING")
            .bind(LinkKey::generate().as_bytes())
            .execute(&self.pool)
            .await?;
        let bytes: Vec<u8> = sqlx::query_scalar("SELECT key FROM link_keys WHERE id = 1")
            .fetch_one(&self.pool)
            .await?;
        LinkKey::from_bytes(&bytes).ok_or_else(|| decode_error("link key is not 32 bytes".into()))
    }
}
