//! `policies/manifest.json`: the shipped policies, their interface spec and their provenance
//! (training command, seed, data, library versions, commit, time, selection KPIs).

use std::path::{Path, PathBuf};

use heatflex_env::observation::OBSERVATION_NAMES;
use heatflex_env::spec::PolicySpec;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::{OnnxPolicy, PolicyError};

/// One shipped policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyEntry {
    pub name: String,
    pub mode: String,
    pub stage: u8,
    /// Stage-3 policies answer flexibility requests.
    pub flexibility: bool,
    pub file: String,
    pub sha256: String,
    pub spec_hash: String,
    pub observations: Vec<String>,
    pub action_nvec: Vec<u8>,
    /// Training provenance and selection KPIs, as the exporter wrote them.
    #[serde(flatten)]
    pub provenance: serde_json::Map<String, serde_json::Value>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub spec_hash: String,
    pub spec: serde_json::Value,
    pub policies: Vec<PolicyEntry>,
    #[serde(skip)]
    pub dir: PathBuf,
}

pub const MANIFEST_FILE: &str = "manifest.json";

/// The folder of the shipped policies: `HEATFLEX_POLICIES`, else `policies/` in the working
/// directory or a parent, else above the executable.
pub fn find_policies_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("HEATFLEX_POLICIES").map(PathBuf::from) {
        return Some(dir);
    }
    let search = |start: &Path| {
        start
            .ancestors()
            .map(|d| d.join("policies"))
            .find(|d| d.join(MANIFEST_FILE).is_file())
    };
    std::env::current_dir()
        .ok()
        .and_then(|d| search(&d))
        .or_else(|| {
            std::env::current_exe()
                .ok()
                .and_then(|e| e.parent().and_then(search))
        })
}

/// SHA-256 of a file, hex.
pub fn sha256_file(path: &Path) -> std::io::Result<String> {
    let bytes = std::fs::read(path)?;
    Ok(Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

impl Manifest {
    /// Reads a manifest and checks that every policy names the observations in the
    /// environment's order.
    pub fn load(dir: &Path) -> Result<Self, PolicyError> {
        let path = dir.join(MANIFEST_FILE);
        let shown = path.display().to_string();
        let problem = |p: String| PolicyError::Manifest {
            path: shown.clone(),
            problem: p,
        };
        let text =
            std::fs::read_to_string(&path).map_err(|e| problem(format!("cannot read: {e}")))?;
        let mut manifest: Manifest =
            serde_json::from_str(&text).map_err(|e| problem(e.to_string()))?;
        for p in &manifest.policies {
            if p.observations != OBSERVATION_NAMES {
                return Err(problem(format!(
                    "policy `{}` lists observations {:?}, the environment's are {:?}",
                    p.name, p.observations, OBSERVATION_NAMES
                )));
            }
        }
        manifest.dir = dir.to_path_buf();
        Ok(manifest)
    }

    pub fn entry(&self, name: &str) -> Option<&PolicyEntry> {
        self.policies.iter().find(|p| p.name == name)
    }

    pub fn names(&self) -> Vec<&str> {
        self.policies.iter().map(|p| p.name.as_str()).collect()
    }

    /// Loads a policy: checksum, spec hash (manifest and model), graph shape.
    pub fn open(&self, name: &str) -> Result<OnnxPolicy, PolicyError> {
        let entry = self.entry(name).ok_or_else(|| PolicyError::Unknown {
            name: name.into(),
            available: self.names().join(", "),
        })?;
        let expected = PolicySpec::current().hash();
        if entry.spec_hash != expected {
            return Err(PolicyError::SpecMismatch {
                policy: name.into(),
                expected,
                found: entry.spec_hash.clone(),
            });
        }
        let file = self.dir.join(&entry.file);
        let found = sha256_file(&file).map_err(|e| PolicyError::Manifest {
            path: file.display().to_string(),
            problem: format!("cannot read the policy file: {e}"),
        })?;
        if found != entry.sha256 {
            return Err(PolicyError::Checksum {
                file: file.display().to_string(),
                expected: entry.sha256.clone(),
                found,
            });
        }
        OnnxPolicy::load(name, &file)
    }
}
