//! Who a record belongs to: the aggregator account that registered the building. Every read and
//! write of the store names one, so that one account never sees another's houses.

use std::fmt;

/// An account name: 1–64 characters of `a-z`, `0-9`, `-` and `_`, starting with a letter or digit.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Owner(String);

/// The account of a single-tenant installation (and the default of every record made before
/// accounts existed).
pub const LOCAL_OWNER: &str = "local";

impl Owner {
    pub fn parse(name: &str) -> Result<Self, String> {
        let valid_first = name
            .bytes()
            .next()
            .is_some_and(|b| b.is_ascii_lowercase() || b.is_ascii_digit());
        let valid_rest = name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-' || b == b'_');
        if name.len() <= 64 && valid_first && valid_rest {
            Ok(Self(name.to_owned()))
        } else {
            Err(format!(
                "`{name}` is not an account name (1–64 of a-z, 0-9, `-`, `_`, starting with a letter or digit)"
            ))
        }
    }

    pub fn local() -> Self {
        Self(LOCAL_OWNER.to_owned())
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for Owner {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn account_names_are_checked() {
        assert_eq!(Owner::parse("local").unwrap(), Owner::local());
        assert!(Owner::parse("agr-1_north").is_ok());
        for bad in ["", "-x", "Upper", "a b", "ä", &"a".repeat(65)] {
            assert!(Owner::parse(bad).is_err(), "{bad:?} accepted");
        }
    }
}
