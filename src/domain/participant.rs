//! UFTP participants as heatflex registers them: a role, an Internet domain, a public key and
//! an endpoint, each checked when a participant is registered.

use super::keys::PublicKey;

/// A registration field that is not acceptable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{detail}")]
pub struct ParticipantError {
    pub field: &'static str,
    pub detail: String,
}

fn refused(field: &'static str, detail: impl Into<String>) -> ParticipantError {
    ParticipantError {
        field,
        detail: detail.into(),
    }
}

/// A participant role.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Role {
    #[serde(rename = "AGR")]
    Agr,
    #[serde(rename = "CRO")]
    Cro,
    #[serde(rename = "DSO")]
    Dso,
}

impl Role {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "AGR" => Some(Role::Agr),
            "CRO" => Some(Role::Cro),
            "DSO" => Some(Role::Dso),
            _ => None,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Role::Agr => "AGR",
            Role::Cro => "CRO",
            Role::Dso => "DSO",
        }
    }
}

/// `([a-z0-9]+(-[a-z0-9]+)*\.)+[a-z]{2,}` of the XSD's InternetDomainType.
pub fn is_domain(s: &str) -> bool {
    let labels: Vec<&str> = s.split('.').collect();
    let Some((tld, rest)) = labels.split_last() else {
        return false;
    };
    !rest.is_empty()
        && tld.len() >= 2
        && tld.bytes().all(|b| b.is_ascii_lowercase())
        && rest.iter().all(|l| {
            !l.is_empty()
                && !l.starts_with('-')
                && !l.ends_with('-')
                && !l.contains("--")
                && l.bytes()
                    .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
        })
}

/// The checks of a participant registration; the error names the field at fault.
pub fn check_participant(
    domain: &str,
    role: &str,
    public_key: &str,
    endpoint: &str,
) -> Result<(), ParticipantError> {
    if !is_domain(domain) {
        return Err(refused(
            "domain",
            format!("`{domain}` is not an Internet domain (lower case, dotted)"),
        ));
    }
    if Role::parse(role).is_none() {
        return Err(refused("role", format!("`{role}` is not AGR, CRO or DSO")));
    }
    PublicKey::from_base64(public_key).map_err(|e| refused("public_key", e.to_string()))?;
    let url = reqwest::Url::parse(endpoint)
        .map_err(|e| refused("endpoint", format!("`{endpoint}`: {e}")))?;
    if !matches!(url.scheme(), "http" | "https") || url.host_str().is_none() {
        return Err(refused(
            "endpoint",
            format!("`{endpoint}` is not an http(s) URL"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registrations_are_checked_field_by_field() {
        let key = crate::domain::keys::PrivateKey::generate()
            .public()
            .to_base64();
        let ok = check_participant("dso.example.org", "DSO", &key, "http://127.0.0.1:9/m");
        assert!(ok.is_ok(), "{ok:?}");
        let field = |r: Result<(), ParticipantError>| Some(r.unwrap_err().field.to_owned());
        assert_eq!(
            field(check_participant("DSO.example", "DSO", &key, "http://a.b/")).as_deref(),
            Some("domain")
        );
        assert_eq!(
            field(check_participant("dso.example", "BRP", &key, "http://a.b/")).as_deref(),
            Some("role")
        );
        assert_eq!(
            field(check_participant(
                "dso.example",
                "DSO",
                "abc",
                "http://a.b/"
            ))
            .as_deref(),
            Some("public_key")
        );
        assert_eq!(
            field(check_participant("dso.example", "DSO", &key, "ftp://a.b/")).as_deref(),
            Some("endpoint")
        );
    }
}
