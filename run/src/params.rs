//! The parameter sets of a run's two roles: the world (`plant.params`: the simulated arm, the
//! fake device behind the bridge) and the model (`model.params`: what the controller, the
//! shaper's inversion and the in-process twin's controller believe). Each is a parameter file
//! relative to the experiment file, or the embedded defaults; a run resolves both once at its
//! start, writes them into its directory and names each file and the SHA-256 of its resolved
//! text in `summary.json`.

use crate::error::ExperimentError;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use sha2::{Digest as _, Sha256};
use std::path::{Path, PathBuf};
use xneck_common::ArmParams;
pub use xneck_offline::experiment::RoleParams;

/// What `summary.json` names as the file of a role that has none.
pub const EMBEDDED_DEFAULTS: &str = "embedded defaults";

/// The experiment's `[model]`: the model the controller and the shaper's inversion are
/// designed on.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelSection {
    /// The model's arm parameters (TOML, as `xneck params` prints), relative to the experiment
    /// file; the controller, the shaper and the in-process twin's controller are handed them.
    /// Default: none, the embedded defaults (whatever `plant.params` is).
    pub params: Option<PathBuf>,
}

/// The two roles that take a parameter set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamsRole {
    /// The world: the simulated plant, the fake device (`plant.params`).
    Plant,
    /// The model: the controller, the shaper's inversion (`model.params`).
    Model,
}

impl ParamsRole {
    /// The experiment key that names the role's file.
    pub fn key(self) -> &'static str {
        match self {
            Self::Plant => "plant.params",
            Self::Model => "model.params",
        }
    }

    /// The file in the run directory that holds the role's resolved set (handed to its
    /// processes as `--params`).
    pub fn file_name(self) -> &'static str {
        match self {
            Self::Plant => "plant_params.toml",
            Self::Model => "model_params.toml",
        }
    }
}

/// One role's parameter set as a run resolved it: where it came from, and what it is.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedParams {
    /// The file as written in the experiment (or given on the command line); `None`: the
    /// embedded defaults.
    pub file: Option<PathBuf>,
    /// The parameter set.
    pub params: ArmParams,
}

impl ResolvedParams {
    /// The set of `file` (as written; read from `dir` when relative) for `role`, or the
    /// embedded defaults without one. An unreadable or refused file is an error naming the
    /// role's key and the path.
    pub fn read(role: ParamsRole, file: Option<&Path>, dir: &Path) -> Result<Self, ExperimentError> {
        let Some(file) = file else { return Ok(Self { file: None, params: ArmParams::default() }) };
        let path = dir.join(file);
        let refused =
            |detail: String| ExperimentError::Params { key: role.key(), path: path.clone(), detail };
        let text = std::fs::read_to_string(&path).map_err(|e| refused(e.to_string()))?;
        let params = ArmParams::from_toml(&text).map_err(|e| refused(e.to_string()))?;
        Ok(Self { file: Some(file.to_path_buf()), params })
    }

    /// The resolved set as TOML: what the run directory's file holds and what is hashed.
    pub fn toml(&self) -> String {
        self.params.to_toml()
    }

    /// What `summary.json` says of it.
    pub fn record(&self) -> ParamsRecord {
        ParamsRecord {
            file: self
                .file
                .as_ref()
                .map_or_else(|| EMBEDDED_DEFAULTS.to_string(), |f| f.display().to_string()),
            sha256: sha256_hex(&self.toml()),
        }
    }
}

/// Both roles' sets as a run resolved them.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedRoles {
    /// The world's.
    pub plant: ResolvedParams,
    /// The model's.
    pub model: ResolvedParams,
}

impl ResolvedRoles {
    /// The role's set.
    pub fn of(&self, role: ParamsRole) -> &ResolvedParams {
        match role {
            ParamsRole::Plant => &self.plant,
            ParamsRole::Model => &self.model,
        }
    }

    /// The two parameter sets, as the in-process run takes them.
    pub fn sets(&self) -> RoleParams {
        RoleParams { plant: self.plant.params, model: self.model.params }
    }

    /// What `summary.json` says of them.
    pub fn record(&self) -> RunParams {
        RunParams { plant: self.plant.record(), model: self.model.record() }
    }
}

/// One role's parameter set in `summary.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ParamsRecord {
    /// The file as written in the experiment (a command line's `--plant-params` or
    /// `--model-params` made absolute), or `embedded defaults`.
    pub file: String,
    /// SHA-256 of the resolved set's TOML text (the run directory's `plant_params.toml` or
    /// `model_params.toml`), lowercase hex.
    pub sha256: String,
}

/// The parameter sets of a run's roles in `summary.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RunParams {
    /// The world's: the simulated plant, the fake device.
    pub plant: ParamsRecord,
    /// The model's: the controller, the shaper's inversion.
    pub model: ParamsRecord,
}

/// SHA-256 of `text` as lowercase hex.
fn sha256_hex(text: &str) -> String {
    Sha256::digest(text.as_bytes()).iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hash_is_sha256_of_the_resolved_text() {
        // FIPS 180-2's "abc".
        assert_eq!(sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        let defaults = ResolvedParams::read(ParamsRole::Model, None, Path::new(".")).unwrap();
        let record = defaults.record();
        assert_eq!(record.file, EMBEDDED_DEFAULTS);
        assert_eq!(record.sha256, sha256_hex(&ArmParams::default().to_toml()));
    }

    #[test]
    fn each_process_is_handed_its_roles_set_and_no_settings_file_carries_a_path() {
        use crate::experiment::Experiment;
        use xneck_runtime::messages::ProcessRole;
        let bridge = "name = \"t\"\n[plant]\nkind = \"udp\"\nparams = \"world.toml\"\n[fake_device]\n\
                      [model]\nparams = \"model.toml\"\n";
        let sim = "name = \"t\"\n[plant]\nparams = \"world.toml\"\n[model]\nparams = \"model.toml\"\n";
        let handed = |text: &str| {
            let launches = Experiment::from_toml(text).unwrap().launches().unwrap();
            for launch in &launches {
                assert!(!launch.config.contains("world.toml") && !launch.config.contains("model.toml"));
            }
            launches.iter().map(|l| (l.role, l.params)).collect::<Vec<_>>()
        };
        let (world, model) = (Some(ParamsRole::Plant), Some(ParamsRole::Model));
        assert_eq!(
            handed(bridge),
            [
                (ProcessRole::Device, world),
                (ProcessRole::Shaper, model),
                (ProcessRole::Controller, model),
                (ProcessRole::Plant, None),
            ],
            "the bridge forwards; the fake device behind it is the world"
        );
        assert_eq!(
            handed(sim),
            [(ProcessRole::Shaper, model), (ProcessRole::Controller, model), (ProcessRole::Plant, world)]
        );
    }

    #[test]
    fn a_missing_or_refused_file_names_the_key_and_the_path() {
        let dir = std::env::temp_dir().join(format!("xneck-params-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("bad.toml"), "pulley_radius_m = -1.0\n").unwrap();
        let cases = [
            (ParamsRole::Plant, "missing.toml", "invalid `plant.params`"),
            (ParamsRole::Model, "bad.toml", "invalid `model.params`"),
        ];
        for (role, file, expected) in cases {
            let e = ResolvedParams::read(role, Some(Path::new(file)), &dir).unwrap_err().to_string();
            assert!(e.starts_with(expected), "{e}");
            assert!(e.contains(&dir.join(file).display().to_string()), "{e}");
        }
        let e = ResolvedParams::read(ParamsRole::Model, Some(Path::new("bad.toml")), &dir).unwrap_err();
        assert!(e.to_string().contains("pulley_radius_m"), "{e}");
        std::fs::remove_dir_all(dir).unwrap();
    }
}
