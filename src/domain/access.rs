//! Who may call the JSON API: scopes, API tokens (a random secret shown once, stored as its
//! SHA-256), the principal a call acts as, and short-lived signed links for pictures and files a
//! browser fetches without an `Authorization` header.

use std::fmt;

use base64::Engine;
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use hmac::{Hmac, Mac};
use sha2::{Digest, Sha256};

use super::Owner;

/// What a token allows. `read` ⊂ `write` ⊂ `admin` ⊂ `operator`; `metrics` allows only the
/// metrics endpoint (and `admin` allows it too); `gateway` only a house gateway's exchange (and
/// `write` allows it too).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scope {
    /// Read the account's records.
    Read,
    /// Read, and create or change the account's records.
    Write,
    /// Everything `write` may, the metrics, and the account's own UFTP messages.
    Admin,
    /// Scrape metrics, nothing else.
    Metrics,
    /// The installation operator: everything `admin` may, the participant registry and the
    /// installation-wide UFTP log (tokens of this scope are made on the command line, as all are).
    Operator,
    /// A house's gateway: telemetry in and instructions out for the one building its token is
    /// bound to, nothing else (`write` and above may make these calls for any of the account's
    /// buildings).
    Gateway,
}

impl Scope {
    pub const ALL: [Scope; 6] = [
        Scope::Read,
        Scope::Write,
        Scope::Admin,
        Scope::Metrics,
        Scope::Operator,
        Scope::Gateway,
    ];

    pub fn parse(text: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|s| s.as_str() == text)
            .ok_or_else(|| {
                format!(
                    "`{text}` is not a scope (read, write, admin, metrics, operator or gateway)"
                )
            })
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Scope::Read => "read",
            Scope::Write => "write",
            Scope::Admin => "admin",
            Scope::Metrics => "metrics",
            Scope::Operator => "operator",
            Scope::Gateway => "gateway",
        }
    }

    /// Whether a token of this scope may make a call that needs `needed`.
    pub fn allows(self, needed: Scope) -> bool {
        matches!(
            (self, needed),
            (Scope::Operator, _)
                | (
                    Scope::Admin,
                    Scope::Read | Scope::Write | Scope::Admin | Scope::Metrics | Scope::Gateway
                )
                | (Scope::Write, Scope::Read | Scope::Write | Scope::Gateway)
                | (Scope::Read, Scope::Read)
                | (Scope::Metrics, Scope::Metrics)
                | (Scope::Gateway, Scope::Gateway)
        )
    }
}

impl fmt::Display for Scope {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The prefix of every token, so that a leaked one is recognisable (secret scanners, logs).
const TOKEN_PREFIX: &str = "hf_";
/// Random bytes in a token.
const TOKEN_BYTES: usize = 32;

/// A token's secret as the caller holds it: `hf_` and 256 random bits in unpadded base64url.
pub struct TokenSecret(String);

impl TokenSecret {
    pub fn generate() -> Self {
        let mut bytes = [0u8; TOKEN_BYTES];
        getrandom::fill(&mut bytes).expect("the operating system provides randomness");
        Self(format!("{TOKEN_PREFIX}{}", URL_SAFE_NO_PAD.encode(bytes)))
    }

    /// The secret as text, to show once.
    pub fn reveal(&self) -> &str {
        &self.0
    }
}

impl fmt::Debug for TokenSecret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("TokenSecret(…)")
    }
}

/// The SHA-256 (hex) under which a presented token is looked up. A fast hash suffices: the
/// secret has 256 random bits, so there is nothing to guess that a slow hash would protect.
pub fn token_digest(presented: &str) -> String {
    hex(&Sha256::digest(presented.as_bytes()))
}

/// Whether text has the shape of a token (checked before any lookup).
pub fn looks_like_token(text: &str) -> bool {
    text.strip_prefix(TOKEN_PREFIX).is_some_and(|rest| {
        rest.len() == 43
            && rest
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
    })
}

/// A stored token, without its secret.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiToken {
    pub id: String,
    pub account: Owner,
    pub scope: Scope,
    pub label: String,
    pub created_at: String,
    pub revoked_at: Option<String>,
    /// The one building a `gateway` token may reach (none for every other scope).
    pub building: Option<String>,
}

/// How a call proved who it is.
#[derive(Debug, Clone, PartialEq)]
pub enum Credential {
    /// A bearer token (its id).
    Token(String),
    /// A signed link, valid for this one path.
    Link { path: String },
}

/// The account and scope a call acts with.
#[derive(Debug, Clone, PartialEq)]
pub struct Principal {
    pub account: Owner,
    pub scope: Scope,
    pub credential: Credential,
    /// The building a gateway token is bound to.
    pub building: Option<String>,
}

/// Longest a signed link may live (seconds).
pub const MAX_LINK_SECONDS: i64 = 3600;

/// Whether a path may be reached through a signed link: what a browser opens or loads from
/// `<img src>` or a download link: an evaluation's files and pictures
/// (`/v1/evaluations/{id}/{file}`, `/v1/evaluations/{id}/plots/{file}`), an offer's page and
/// picture (`/v1/flex-offers/{id}`, `/v1/flex-offers/{id}/{file}`).
pub fn signable_path(path: &str) -> bool {
    let plain = |s: &&str| {
        !s.is_empty()
            && s.len() <= 128
            && s.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b))
            && *s != "."
            && *s != ".."
    };
    let segments = |rest: &str| -> Vec<String> { rest.split('/').map(str::to_owned).collect() };
    let (parts, evaluation) = if let Some(rest) = path.strip_prefix("/v1/evaluations/") {
        (segments(rest), true)
    } else if let Some(rest) = path.strip_prefix("/v1/flex-offers/") {
        (segments(rest), false)
    } else {
        return false;
    };
    let parts: Vec<&str> = parts.iter().map(String::as_str).collect();
    let shape = matches!(
        (evaluation, parts.as_slice()),
        (true, [_, _] | [_, "plots", _]) | (false, [_] | [_, _])
    );
    shape && parts.iter().all(plain)
}

/// Why a signed link was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    #[error("the link expired")]
    Expired,
    #[error("the link's signature does not match its path, account and expiry")]
    BadSignature,
    #[error("this path cannot be reached through a signed link")]
    NotSignable,
}

/// The installation's link-signing key (HMAC-SHA256), shared by every process on the database.
#[derive(Clone)]
pub struct LinkKey([u8; 32]);

impl fmt::Debug for LinkKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("LinkKey(…)")
    }
}

impl LinkKey {
    pub fn generate() -> Self {
        let mut key = [0u8; 32];
        getrandom::fill(&mut key).expect("the operating system provides randomness");
        Self(key)
    }

    pub fn from_bytes(bytes: &[u8]) -> Option<Self> {
        bytes.try_into().ok().map(Self)
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.0
    }

    fn mac(&self, account: &Owner, path: &str, expires: i64) -> Hmac<Sha256> {
        let mut mac = Hmac::<Sha256>::new_from_slice(&self.0).expect("HMAC takes any key length");
        mac.update(format!("GET\n{path}\n{account}\n{expires}").as_bytes());
        mac
    }

    /// The signature of a link to `path` for `account`, valid until `expires` (Unix seconds).
    pub fn sign(&self, account: &Owner, path: &str, expires: i64) -> String {
        URL_SAFE_NO_PAD.encode(self.mac(account, path, expires).finalize().into_bytes())
    }

    /// Checks a link at time `now` (Unix seconds); compares in constant time.
    pub fn verify(
        &self,
        account: &Owner,
        path: &str,
        expires: i64,
        signature: &str,
        now: i64,
    ) -> Result<(), LinkError> {
        if !signable_path(path) {
            return Err(LinkError::NotSignable);
        }
        let presented = URL_SAFE_NO_PAD
            .decode(signature)
            .map_err(|_| LinkError::BadSignature)?;
        self.mac(account, path, expires)
            .verify_slice(&presented)
            .map_err(|_| LinkError::BadSignature)?;
        if now >= expires {
            return Err(LinkError::Expired);
        }
        Ok(())
    }
}

/// Lower-case hexadecimal of `bytes`.
pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scopes_nest_and_metrics_and_gateway_stand_apart() {
        use Scope::*;
        let allowed: Vec<(Scope, Scope)> = Scope::ALL
            .into_iter()
            .flat_map(|have| Scope::ALL.into_iter().map(move |need| (have, need)))
            .filter(|(have, need)| have.allows(*need))
            .collect();
        assert_eq!(
            allowed,
            vec![
                (Read, Read),
                (Write, Read),
                (Write, Write),
                (Write, Gateway),
                (Admin, Read),
                (Admin, Write),
                (Admin, Admin),
                (Admin, Metrics),
                (Admin, Gateway),
                (Metrics, Metrics),
                (Operator, Read),
                (Operator, Write),
                (Operator, Admin),
                (Operator, Metrics),
                (Operator, Operator),
                (Operator, Gateway),
                (Gateway, Gateway),
            ]
        );
        for s in Scope::ALL {
            assert_eq!(Scope::parse(s.as_str()), Ok(s));
        }
        assert!(Scope::parse("root").is_err());
    }

    #[test]
    fn tokens_are_random_shaped_and_hashed() {
        let a = TokenSecret::generate();
        let b = TokenSecret::generate();
        assert_ne!(a.reveal(), b.reveal());
        assert!(looks_like_token(a.reveal()), "{}", a.reveal());
        assert!(!looks_like_token("hf_short"));
        assert!(!looks_like_token(&a.reveal().replace("hf_", "xx_")));
        let digest = token_digest(a.reveal());
        assert_eq!(digest.len(), 64);
        assert_ne!(digest, token_digest(b.reveal()));
        assert!(!format!("{a:?}").contains(&a.reveal()[3..]));
        // SHA-256("abc"), FIPS 180-2 appendix B.1.
        assert_eq!(
            token_digest("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn a_link_is_valid_for_its_path_account_and_time_only() {
        let key = LinkKey::generate();
        let alice = Owner::parse("alice").unwrap();
        let bob = Owner::parse("bob").unwrap();
        let path = "/v1/evaluations/e1/plots/day.png";
        let sig = key.sign(&alice, path, 1_000);
        assert_eq!(key.verify(&alice, path, 1_000, &sig, 999), Ok(()));
        assert_eq!(
            key.verify(&alice, path, 1_000, &sig, 1_000),
            Err(LinkError::Expired)
        );
        assert_eq!(
            key.verify(&bob, path, 1_000, &sig, 999),
            Err(LinkError::BadSignature)
        );
        assert_eq!(
            key.verify(&alice, path, 2_000, &sig, 999),
            Err(LinkError::BadSignature)
        );
        let other = "/v1/evaluations/e2/plots/day.png";
        assert_eq!(
            key.verify(&alice, other, 1_000, &sig, 999),
            Err(LinkError::BadSignature)
        );
        assert_eq!(
            LinkKey::generate().verify(&alice, path, 1_000, &sig, 999),
            Err(LinkError::BadSignature)
        );
        assert_eq!(
            key.verify(&alice, path, 1_000, "!!", 999),
            Err(LinkError::BadSignature)
        );
    }

    #[test]
    fn only_what_a_browser_opens_of_evaluations_and_offers_is_signable() {
        for ok in [
            "/v1/evaluations/e1/report.md",
            "/v1/evaluations/e1/plots/day.svg",
            "/v1/flex-offers/o1",
            "/v1/flex-offers/o1/plot.png",
        ] {
            assert!(signable_path(ok), "{ok}");
        }
        for bad in [
            "/v1/evaluations/e1",
            "/v1/evaluations",
            "/v1/buildings/b1",
            "/v1/evaluations/e1/plots/../x",
            "/v1/evaluations/e1/plots/a/b",
            "/v1/evaluations//report.md",
            "/v1/participants/DSO/x",
            "/v1/flex-offers/",
            "/v1/flex-offers/o1/plots/x.png",
            "/v1/flex-offers/o1/..",
            "/v1/flex-orders/o1",
        ] {
            assert!(!signable_path(bad), "{bad}");
        }
    }
}
