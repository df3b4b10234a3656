//! The controllers the service can run, by name: the rule-based benchmark and every policy of
//! the shipped manifest.

use std::path::Path;

use heatflex_env::{Controller, Mode, Rbc};
use heatflex_policy::{Manifest, PolicyError, manifest};

/// The controllers available to this process.
#[derive(Debug, Clone, Default)]
pub struct Controllers {
    manifest: Option<Manifest>,
}

/// A controller that cannot be had.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerLookupError {
    #[error("unknown controller `{name}` (available: {available})")]
    Unknown { name: String, available: String },
    #[error(transparent)]
    Policy(#[from] PolicyError),
}

impl Controllers {
    /// The RBC plus the policies in `dir` (or the discovered `policies/` folder, if any).
    pub fn discover(dir: Option<&Path>) -> Result<Self, PolicyError> {
        let dir = match dir {
            Some(d) => Some(d.to_path_buf()),
            None => manifest::find_policies_dir(),
        };
        let manifest = match dir {
            Some(d) if d.join(manifest::MANIFEST_FILE).is_file() => Some(Manifest::load(&d)?),
            Some(d) if std::env::var_os("HEATFLEX_POLICIES").is_some() => {
                return Err(PolicyError::Manifest {
                    path: d.join(manifest::MANIFEST_FILE).display().to_string(),
                    problem: "no such file".into(),
                });
            }
            _ => None,
        };
        Ok(Self { manifest })
    }

    pub fn manifest(&self) -> Option<&Manifest> {
        self.manifest.as_ref()
    }

    /// Names of the available controllers: `rbc` first, then the policies.
    pub fn available(&self) -> Vec<String> {
        let mut names = vec!["rbc".to_owned()];
        if let Some(m) = &self.manifest {
            names.extend(m.names().into_iter().map(str::to_owned));
        }
        names
    }

    /// The operating mode a controller's observations carry (the RBC's is irrelevant to it).
    pub fn mode_of(&self, name: &str) -> Mode {
        self.manifest
            .as_ref()
            .and_then(|m| m.entry(name))
            .and_then(|e| Mode::parse(&e.mode))
            .unwrap_or(Mode::Comfort)
    }

    /// A fresh controller of the given name.
    pub fn build(&self, name: &str) -> Result<Box<dyn Controller>, ControllerLookupError> {
        if name == "rbc" {
            return Ok(Box::new(Rbc::default()));
        }
        match &self.manifest {
            Some(m) if m.entry(name).is_some() => Ok(Box::new(m.open(name)?)),
            _ => Err(ControllerLookupError::Unknown {
                name: name.to_owned(),
                available: self.available().join(", "),
            }),
        }
    }
}
