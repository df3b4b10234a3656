//! Accounts and API tokens (managed from the CLI, against the database alone; the JSON API
//! authenticates with them), the first admin token of a fresh installation, and short-lived
//! signed links.

use crate::domain::Owner;
use crate::domain::access::{
    ApiToken, Credential, LinkError, MAX_LINK_SECONDS, Principal, Scope, TokenSecret,
    looks_like_token, signable_path, token_digest,
};

use super::{ServiceError, ServiceResult, Services, new_id, now_text};
use crate::store::Accounts;

/// A link to one path that works without a token until it expires.
#[derive(Debug, Clone, PartialEq)]
pub struct SignedLink {
    /// Path and query, to put after the server's base URL.
    pub url: String,
    pub expires_at: chrono::DateTime<chrono::Utc>,
}

/// Creates an account; a conflict when the name is taken.
pub async fn create_account<D: Accounts + ?Sized>(db: &D, name: &str) -> ServiceResult<Owner> {
    let owner = Owner::parse(name).map_err(|e| ServiceError::invalid("name", e))?;
    if !db.create_account(&owner).await? {
        return Err(ServiceError::conflict(
            Some("name"),
            format!("account `{owner}` exists already"),
        ));
    }
    Ok(owner)
}

/// Every account with its creation time.
pub async fn accounts<D: Accounts + ?Sized>(db: &D) -> ServiceResult<Vec<(Owner, String)>> {
    Ok(db.accounts().await?)
}

/// Makes a token for an account (a `gateway` token for one of its buildings, and only that
/// scope is bound to a building); the secret is returned here and never again.
pub async fn create_token<D: Accounts + ?Sized>(
    db: &D,
    account: &str,
    scope: &str,
    label: &str,
    building: Option<&str>,
) -> ServiceResult<(ApiToken, TokenSecret)> {
    let account = Owner::parse(account).map_err(|e| ServiceError::invalid("account", e))?;
    let scope = Scope::parse(scope).map_err(|e| ServiceError::invalid("scope", e))?;
    match (scope, building) {
        (Scope::Gateway, None) => {
            return Err(ServiceError::invalid(
                "building",
                "a gateway token needs the building it serves (`--building ID`)",
            ));
        }
        (other, Some(_)) if other != Scope::Gateway => {
            return Err(ServiceError::invalid(
                "building",
                format!("only a gateway token is bound to a building, not a `{other}` one"),
            ));
        }
        _ => {}
    }
    if label.chars().count() > 200 || label.chars().any(char::is_control) {
        return Err(ServiceError::invalid(
            "label",
            "a label is at most 200 printable characters",
        ));
    }
    let secret = TokenSecret::generate();
    let token = ApiToken {
        id: new_id(),
        account,
        scope,
        label: label.to_owned(),
        created_at: now_text(),
        revoked_at: None,
        building: building.map(str::to_owned),
    };
    if !db
        .insert_token(&token, &token_digest(secret.reveal()))
        .await?
    {
        return Err(match &token.building {
            // The account's building, or the account itself, is missing: told alike.
            Some(b) => ServiceError::not_found("building", b, Some("building")),
            None => ServiceError::not_found("account", token.account.as_str(), Some("account")),
        });
    }
    Ok((token, secret))
}

pub async fn tokens<D: Accounts + ?Sized>(
    db: &D,
    account: Option<&str>,
) -> ServiceResult<Vec<ApiToken>> {
    let account = account
        .map(|a| Owner::parse(a).map_err(|e| ServiceError::invalid("account", e)))
        .transpose()?;
    Ok(db.tokens(account.as_ref()).await?)
}

pub async fn revoke_token<D: Accounts + ?Sized>(db: &D, id: &str) -> ServiceResult<()> {
    if db.revoke_token(id).await? {
        Ok(())
    } else {
        Err(ServiceError::not_found("unrevoked token", id, Some("id")))
    }
}

impl Services {
    /// On a database where no token was ever made: an admin token of the `local` account.
    pub async fn first_admin_token(&self) -> ServiceResult<Option<TokenSecret>> {
        if self.db.token_count().await? > 0 {
            return Ok(None);
        }
        let (_, secret) = create_token(
            &*self.db,
            Owner::local().as_str(),
            Scope::Operator.as_str(),
            "made at first start",
            None,
        )
        .await?;
        Ok(Some(secret))
    }

    /// The principal of a presented bearer token; `None` when it is no valid token (malformed,
    /// unknown or revoked, deliberately not told apart).
    pub async fn authenticate(&self, presented: &str) -> ServiceResult<Option<Principal>> {
        if !looks_like_token(presented) {
            return Ok(None);
        }
        Ok(self
            .db
            .token_by_digest(&token_digest(presented))
            .await?
            .map(|t| Principal {
                account: t.account,
                scope: t.scope,
                credential: Credential::Token(t.id),
                building: t.building,
            }))
    }

    /// A link that lets a browser fetch `path` for the caller's account for `seconds`.
    pub fn sign_link(
        &self,
        caller: &Principal,
        path: &str,
        seconds: i64,
    ) -> ServiceResult<SignedLink> {
        if !signable_path(path) {
            return Err(ServiceError::invalid(
                "path",
                format!(
                    "`{path}` cannot be signed: only /v1/evaluations/{{id}}/{{file}}, /v1/evaluations/{{id}}/plots/{{file}}, /v1/flex-offers/{{id}} and /v1/flex-offers/{{id}}/{{file}} can"
                ),
            ));
        }
        if !(1..=MAX_LINK_SECONDS).contains(&seconds) {
            return Err(ServiceError::invalid(
                "expires_in_seconds",
                format!("a link lives 1..={MAX_LINK_SECONDS} s"),
            ));
        }
        let expires_at = self.settings.clock.now() + chrono::Duration::seconds(seconds);
        let expires = expires_at.timestamp();
        let signature = self.link_key.sign(&caller.account, path, expires);
        Ok(SignedLink {
            url: format!(
                "{path}?account={}&expires={expires}&signature={signature}",
                caller.account
            ),
            expires_at: chrono::DateTime::from_timestamp(expires, 0).unwrap_or(expires_at),
        })
    }

    /// The principal of a signed link: read access to that one path.
    pub fn follow_link(
        &self,
        path: &str,
        account: &str,
        expires: i64,
        signature: &str,
    ) -> Result<Principal, LinkError> {
        let account = Owner::parse(account).map_err(|_| LinkError::BadSignature)?;
        self.link_key.verify(
            &account,
            path,
            expires,
            signature,
            self.settings.clock.now().timestamp(),
        )?;
        Ok(Principal {
            account,
            scope: Scope::Read,
            credential: Credential::Link {
                path: path.to_owned(),
            },
            building: None,
        })
    }
}
