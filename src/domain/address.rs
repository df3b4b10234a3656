//! Identifiers that check themselves when they are made: a UFTP entity address (a congestion
//! point) and a UUID message or conversation id.

use std::fmt;
use std::str::FromStr;

/// A UFTP `EntityAddress`: `ean.` + 12..34 digits, or `ea1.YYYY-MM.domain:id`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct EntityAddress(String);

/// Text that is not what its type requires; the message says what was expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{value}` is not {expected}")]
pub struct ParseError {
    pub value: String,
    pub expected: &'static str,
}

impl EntityAddress {
    pub const EXPECTED: &'static str =
        "a UFTP EntityAddress (ean. + 12..34 digits, or ea1.YYYY-MM.domain:id)";

    pub fn as_str(&self) -> &str {
        &self.0
    }

    fn valid(s: &str) -> bool {
        if let Some(digits) = s.strip_prefix("ean.") {
            return (12..=34).contains(&digits.len()) && digits.bytes().all(|b| b.is_ascii_digit());
        }
        if let Some(rest) = s.strip_prefix("ea1.") {
            let b = rest.as_bytes();
            return b.len() > 9
                && b[..4].iter().all(u8::is_ascii_digit)
                && b[4] == b'-'
                && b[5..7].iter().all(u8::is_ascii_digit)
                && b[7] == b'.'
                && rest[8..].contains(':');
        }
        false
    }
}

impl FromStr for EntityAddress {
    type Err = ParseError;
    fn from_str(s: &str) -> Result<Self, ParseError> {
        if Self::valid(s) {
            Ok(Self(s.to_owned()))
        } else {
            Err(ParseError {
                value: s.to_owned(),
                expected: Self::EXPECTED,
            })
        }
    }
}

impl fmt::Display for EntityAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// The UUIDType of the UFTP schemas: 8-4-4-4-12 hexadecimal digits.
pub fn is_uuid(s: &str) -> bool {
    let groups: Vec<&str> = s.split('-').collect();
    groups.len() == 5
        && groups
            .iter()
            .zip([8, 4, 4, 4, 12])
            .all(|(g, n)| g.len() == n && g.bytes().all(|b| b.is_ascii_hexdigit()))
}

/// A UFTP message or conversation id (UUIDType).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct UftpId(String);

impl UftpId {
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl FromStr for UftpId {
    type Err = ParseError;
    fn from_str(s: &str) -> Result<Self, ParseError> {
        if is_uuid(s) {
            Ok(Self(s.to_owned()))
        } else {
            Err(ParseError {
                value: s.to_owned(),
                expected: "a UUID",
            })
        }
    }
}

impl fmt::Display for UftpId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entity_addresses() {
        assert!("ean.871685900012636543".parse::<EntityAddress>().is_ok());
        assert!(
            "ea1.2024-01.heatflex.example:cp-1"
                .parse::<EntityAddress>()
                .is_ok()
        );
        assert!("ean.12345".parse::<EntityAddress>().is_err(), "too short");
        assert!("ean.8716859000126365a3".parse::<EntityAddress>().is_err());
        assert!("ea1.2024-1.x:y".parse::<EntityAddress>().is_err());
        assert!(
            "ea1.2024-01.domain".parse::<EntityAddress>().is_err(),
            "no id"
        );
        let e = "cp-1".parse::<EntityAddress>().unwrap_err();
        assert!(e.to_string().contains("EntityAddress"), "{e}");
    }

    #[test]
    fn uuids() {
        assert!(
            "6f1c2b9e-0a4b-4c55-9d1e-3b2a1c0d9e8f"
                .parse::<UftpId>()
                .is_ok()
        );
        assert!(
            "6f1c2b9e0a4b4c559d1e3b2a1c0d9e8f"
                .parse::<UftpId>()
                .is_err()
        );
        assert!(
            "6f1c2b9e-0a4b-4c55-9d1e-3b2a1c0d9e8g"
                .parse::<UftpId>()
                .is_err()
        );
    }
}
