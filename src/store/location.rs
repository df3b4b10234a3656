//! Where the store lives, as `--db` and `HEATFLEX_DB` give it: a `postgres://` (or
//! `postgresql://`) URL selects PostgreSQL; anything else is the path of a SQLite file.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// The database engine behind a [`DatabaseUrl`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

/// A parsed `--db`: a SQLite file or a PostgreSQL connection URL.
#[derive(Clone, PartialEq, Eq)]
pub enum DatabaseUrl {
    Sqlite(PathBuf),
    Postgres(String),
}

impl DatabaseUrl {
    pub fn sqlite(path: impl Into<PathBuf>) -> Self {
        Self::Sqlite(path.into())
    }

    pub fn backend(&self) -> Backend {
        match self {
            Self::Sqlite(_) => Backend::Sqlite,
            Self::Postgres(_) => Backend::Postgres,
        }
    }

    /// The SQLite file, if this is one.
    pub fn sqlite_path(&self) -> Option<&Path> {
        match self {
            Self::Sqlite(path) => Some(path),
            Self::Postgres(_) => None,
        }
    }

    /// What the driver connects with (it may hold a password: never log it, log `self`).
    pub fn connection_string(&self) -> String {
        match self {
            // `mode=rwc`: create the file when it is missing.
            Self::Sqlite(path) => format!("sqlite://{}?mode=rwc", path.display()),
            Self::Postgres(url) => url.clone(),
        }
    }
}

impl From<PathBuf> for DatabaseUrl {
    fn from(path: PathBuf) -> Self {
        Self::Sqlite(path)
    }
}

impl From<&Path> for DatabaseUrl {
    fn from(path: &Path) -> Self {
        Self::Sqlite(path.to_path_buf())
    }
}

impl FromStr for DatabaseUrl {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        if s.is_empty() {
            return Err("the database is empty: give a SQLite file or a postgres:// URL".into());
        }
        if s.starts_with("postgres://") || s.starts_with("postgresql://") {
            return Ok(Self::Postgres(s.to_owned()));
        }
        if let Some((scheme, _)) = s.split_once("://") {
            return Err(format!(
                "unsupported database URL scheme `{scheme}://`: give a SQLite file or a postgres:// URL"
            ));
        }
        Ok(Self::Sqlite(PathBuf::from(s)))
    }
}

/// Shows the database with any password replaced by `***`.
impl fmt::Display for DatabaseUrl {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Sqlite(path) => write!(f, "{}", path.display()),
            Self::Postgres(url) => f.write_str(&redact_password(url)),
        }
    }
}

impl fmt::Debug for DatabaseUrl {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "DatabaseUrl({self})")
    }
}

/// `postgres://user:secret@host/db` → `postgres://user:***@host/db`.
fn redact_password(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_owned();
    };
    let (authority, tail) = rest.split_at(rest.find(['/', '?']).unwrap_or(rest.len()));
    match authority.rsplit_once('@') {
        Some((credentials, host)) => match credentials.split_once(':') {
            Some((user, _)) => format!("{scheme}://{user}:***@{host}{tail}"),
            None => url.to_owned(),
        },
        None => url.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_select_postgres_and_paths_select_sqlite() {
        assert_eq!(
            "postgres://h/db".parse::<DatabaseUrl>().unwrap().backend(),
            Backend::Postgres
        );
        assert_eq!(
            "postgresql://h/db"
                .parse::<DatabaseUrl>()
                .unwrap()
                .backend(),
            Backend::Postgres
        );
        let file: DatabaseUrl = "data/heatflex.db".parse().unwrap();
        assert_eq!(file.sqlite_path(), Some(Path::new("data/heatflex.db")));
        assert!(
            "mysql://h/db"
                .parse::<DatabaseUrl>()
                .unwrap_err()
                .contains("mysql://")
        );
        assert!("  ".parse::<DatabaseUrl>().is_err());
    }

    #[test]
    fn passwords_are_not_shown() {
        let url: DatabaseUrl =
            "postgres://heatflex:s3cret@db.internal:5432/heatflex?sslmode=require"
                .parse()
                .unwrap();
        let shown = url.to_string();
        assert!(!shown.contains("s3cret"), "{shown}");
        assert_eq!(
            shown,
            "postgres://heatflex:***@db.internal:5432/heatflex?sslmode=require"
        );
        assert!(!format!("{url:?}").contains("s3cret"));
        let no_password: DatabaseUrl = "postgres://heatflex@h/db".parse().unwrap();
        assert_eq!(no_password.to_string(), "postgres://heatflex@h/db");
    }
}
