//! UFTP participants as heatflex registers them: a role, an Internet domain, a public key, an
//! endpoint and, for a DSO, its congestion points and its market's time, each checked when a
//! participant is registered.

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

/// The time zone a DSO's market keeps when none is given: heatflex's houses are Swedish.
pub const DEFAULT_TIME_ZONE: &str = "Europe/Stockholm";

/// The ISP length of a DSO's market when none is given: UFTP's ISP is market-wide, PT15M in the
/// Nordics since the 15-minute imbalance settlement of 2023.
pub const DEFAULT_ISP_DURATION: &str = "PT15M";

fn default_time_zone() -> String {
    DEFAULT_TIME_ZONE.to_owned()
}

fn default_isp_duration() -> String {
    DEFAULT_ISP_DURATION.to_owned()
}

/// A participant to register (from the API or the configuration file).
#[derive(Debug, Clone, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticipantEntry {
    pub domain: String,
    pub role: String,
    pub public_key: String,
    pub endpoint: String,
    /// For a DSO: the congestion points it may send FlexRequests for, and whose day-ahead
    /// D-Prognoses it gets.
    #[serde(default)]
    pub congestion_points: Vec<String>,
    /// For a DSO: the IANA time zone of its market, in which a day-ahead D-Prognosis's day and
    /// `--day-ahead-at` are local.
    #[serde(default = "default_time_zone")]
    pub time_zone: String,
    /// For a DSO: the ISP length of its day-ahead D-Prognoses (`PT15M`, `PT30M`, `PT1H`).
    #[serde(default = "default_isp_duration")]
    pub isp_duration: String,
}

/// Checks a DSO market's time zone and ISP length; the error names the field at fault.
pub fn check_market_time(time_zone: &str, isp_duration: &str) -> Result<(), ParticipantError> {
    if super::time::parse_time_zone(time_zone).is_none() {
        return Err(refused(
            "time_zone",
            format!("`{time_zone}` is not an IANA time zone such as Europe/Stockholm"),
        ));
    }
    if super::time::parse_isp_duration(isp_duration).is_none() {
        return Err(refused(
            "isp_duration",
            format!(
                "`{isp_duration}` is not an ISP length heatflex simulates (one of {})",
                super::time::SUPPORTED_DURATIONS.join(", ")
            ),
        ));
    }
    Ok(())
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
