//! The per-patient model registry: every model a patient has had, versioned as `models/<patient>/v<N>.onnx`,
//! described by `models/<patient>/manifest.json` (creation time, sha256, how it was made, its evaluation,
//! and the history of which version was current), with `models/<patient>/current` naming the active one.
//!
//! # Decisions
//! - **`current`** is the format the assist server reads (`server::models::resolve`): one line naming the
//!   model file in that directory, e.g. `v3.onnx\n`. The server resolves it at each HELLO, so a new session
//!   picks up a promotion and a session in progress keeps the model it was given.
//! - **Atomic switch**: `current` and `manifest.json` are written to a temporary file in the same directory,
//!   fsynced, renamed over the old one, and the directory is fsynced, so a crash leaves either the old or the
//!   new file, never a torn one. A new `v<N>.onnx` is claimed with `create_new` (two writers cannot both get
//!   `N`), written, fsynced, and then checked by loading it with the real inference backend (tract); a file
//!   that fails to load is deleted and never registered.
//! - **Promote** loads the file again (tract) and checks its sha256 against the manifest before switching:
//!   a model file that fails to load, or was changed after registration, is never promoted.
//! - **One writer at a time**: every read-modify-write of `manifest.json` and `current` (add, promote,
//!   rollback, set an evaluation) holds an exclusive lock on `models/<patient>/.lock` (the OS's advisory
//!   file lock, `std::fs::File::lock`, released when the holder ends, even by a crash), so two
//!   `iart retrain`s at once both land as distinct versions. Writing and checking a new model file, the
//!   slow part, happens before the lock is taken.
//! - **Rollback** makes current the version that was current before the present one (the promotion
//!   history is a stack; each rollback pops one entry), checked as a promotion is.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use sha2::Digest;

use iart_model::{Backend, LstmWeights, ModelMeta};

use iart_data::layout::{atomic_write, read_current, sync_dir, CurrentError, CURRENT_FILE};
use iart_model as model;

/// The manifest's file name inside `models/<patient>/`.
pub const MANIFEST_FILE: &str = "manifest.json";
/// The lock file every registry writer holds, inside `models/<patient>/`.
pub const LOCK_FILE: &str = ".lock";

/// Errors of the registry; each names the file or the version.
#[derive(Debug, thiserror::Error)]
pub enum RegistryError {
    /// The patient id is not `[A-Za-z0-9_-]{1,64}`.
    #[error("bad patient id: {0}")]
    Patient(String),
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// `manifest.json` is not valid.
    #[error("{}: not a valid registry manifest: {message}", path.display())]
    Manifest {
        /// The manifest.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The model file does not load.
    #[error("model {} does not load, so it is not {action}: {source}", path.display())]
    Load {
        /// The model file.
        path: PathBuf,
        /// `registered` or `promoted`.
        action: &'static str,
        /// Why.
        #[source]
        source: Box<model::ModelError>,
    },
    /// The model file's bytes differ from the registered ones.
    #[error("model {}: sha256 {found} differs from the registered {expected}; the file was changed after registration, so it is not promoted", path.display())]
    Changed {
        /// The model file.
        path: PathBuf,
        /// sha256 in the manifest.
        expected: String,
        /// sha256 on disk.
        found: String,
    },
    /// No such version.
    #[error("patient {patient} has no model v{version} (registered: {known})")]
    UnknownVersion {
        /// The patient.
        patient: String,
        /// The version asked for.
        version: u32,
        /// Registered versions.
        known: String,
    },
    /// Nothing to roll back to.
    #[error("patient {0}: nothing to roll back to (no earlier current model in the history)")]
    NoRollback(String),
    /// The model could not be serialised.
    #[error(transparent)]
    Model(Box<model::ModelError>),
    /// The patient's `current` file cannot be read or names no model file.
    #[error(transparent)]
    Current(#[from] CurrentError),
}

/// One registered model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    /// `N` of `v<N>.onnx`.
    pub version: u32,
    /// File name in the patient's directory.
    pub file: String,
    /// Hex sha256 of the file.
    pub sha256: String,
    /// Registration time (Unix seconds).
    pub created_unix: f64,
    /// How it was made: `train`, `retrain`, `import`.
    pub kind: String,
    /// The file the training started from (warm start), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parent: Option<String>,
    /// Free-form description of the run (β, data, epochs, timing).
    #[serde(default)]
    pub info: serde_json::Value,
    /// The model's evaluation (filled by whoever evaluates it; `iart models show` prints it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub evaluation: Option<serde_json::Value>,
}

/// A change of the current model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Switch {
    /// The file that became current.
    pub file: String,
    /// `promote` or `rollback`.
    pub action: String,
    /// When (Unix seconds).
    pub at_unix: f64,
}

/// `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The patient the directory belongs to.
    pub patient: String,
    /// Registered models, by version.
    pub models: Vec<Entry>,
    /// Promotion stack: the last entry is the current model.
    pub history: Vec<Switch>,
}

/// One patient's directory of models.
#[derive(Debug, Clone)]
pub struct Registry {
    /// `models/<patient>`.
    dir: PathBuf,
    /// The patient id.
    patient: String,
}

fn now_unix() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(sha2::Sha256::digest(bytes))
}

impl Registry {
    /// The registry of `patient` under `models_dir` (nothing is created until a model is added).
    pub fn open(models_dir: &Path, patient: &str) -> Result<Self, RegistryError> {
        iart_data::layout::validate_patient(patient).map_err(RegistryError::Patient)?;
        Ok(Registry {
            dir: models_dir.join(patient),
            patient: patient.to_string(),
        })
    }

    /// `models/<patient>`.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The patient id.
    pub fn patient(&self) -> &str {
        &self.patient
    }

    fn manifest_path(&self) -> PathBuf {
        self.dir.join(MANIFEST_FILE)
    }

    /// Waits for, and holds until dropped, the exclusive lock of this patient's registry.
    fn lock(&self) -> Result<std::fs::File, RegistryError> {
        let path = self.dir.join(LOCK_FILE);
        let io = |source| RegistryError::Io {
            path: path.clone(),
            source,
        };
        std::fs::create_dir_all(&self.dir).map_err(io)?;
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(io)?;
        file.lock().map_err(io)?;
        Ok(file)
    }

    /// The manifest (an empty one when the directory has none yet).
    pub fn manifest(&self) -> Result<Manifest, RegistryError> {
        let path = self.manifest_path();
        match std::fs::read_to_string(&path) {
            Ok(text) => {
                let m: Manifest =
                    serde_json::from_str(&text).map_err(|e| RegistryError::Manifest {
                        path: path.clone(),
                        message: e.to_string(),
                    })?;
                if m.patient != self.patient {
                    return Err(RegistryError::Manifest {
                        path,
                        message: format!(
                            "it belongs to patient {:?}, not {:?}",
                            m.patient, self.patient
                        ),
                    });
                }
                Ok(m)
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Manifest {
                patient: self.patient.clone(),
                models: Vec::new(),
                history: Vec::new(),
            }),
            Err(source) => Err(RegistryError::Io { path, source }),
        }
    }

    fn save(&self, m: &Manifest) -> Result<(), RegistryError> {
        let mut text = serde_json::to_string_pretty(m).map_err(|e| RegistryError::Manifest {
            path: self.manifest_path(),
            message: e.to_string(),
        })?;
        text.push('\n');
        let path = self.manifest_path();
        atomic_write(&path, text.as_bytes()).map_err(|source| RegistryError::Io { path, source })
    }

    /// The file named by `current`, if there is one.
    pub fn current(&self) -> Result<Option<String>, RegistryError> {
        Ok(read_current(&self.dir)?)
    }

    /// The path of a registered file.
    pub fn path_of(&self, file: &str) -> PathBuf {
        self.dir.join(file)
    }

    /// The entry of `version`.
    pub fn entry(&self, version: u32) -> Result<Entry, RegistryError> {
        let m = self.manifest()?;
        Ok(m.models[self.index_of(&m, version)?].clone())
    }

    /// Where `version` is in `m.models`, or [`RegistryError::UnknownVersion`] naming the known ones.
    fn index_of(&self, m: &Manifest, version: u32) -> Result<usize, RegistryError> {
        m.models
            .iter()
            .position(|e| e.version == version)
            .ok_or_else(|| RegistryError::UnknownVersion {
                patient: self.patient.clone(),
                version,
                known: known(m),
            })
    }

    /// Writes `weights` + `meta` as the next `v<N>.onnx`, checks that it loads, and registers it (not
    /// promoted). On any failure nothing is left behind.
    pub fn add(
        &self,
        weights: &LstmWeights,
        meta: &ModelMeta,
        kind: &str,
        parent: Option<String>,
        info: serde_json::Value,
    ) -> Result<Entry, RegistryError> {
        let bytes =
            model::onnx_bytes(weights, meta).map_err(|e| RegistryError::Model(Box::new(e)))?;
        self.add_bytes(&bytes, kind, parent, info)
    }

    /// As [`add`](Self::add) for the bytes of an ONNX file (e.g. `iart models import`).
    pub fn add_bytes(
        &self,
        bytes: &[u8],
        kind: &str,
        parent: Option<String>,
        info: serde_json::Value,
    ) -> Result<Entry, RegistryError> {
        std::fs::create_dir_all(&self.dir).map_err(|source| RegistryError::Io {
            path: self.dir.clone(),
            source,
        })?;
        let mut version = self
            .manifest()?
            .models
            .iter()
            .map(|e| e.version)
            .max()
            .unwrap_or(0)
            + 1;
        // Claim the file name exclusively (a concurrent writer, or a stray file, takes the next one).
        let (path, mut file) = loop {
            let path = self.dir.join(format!("v{version}.onnx"));
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(f) => break (path, f),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => version += 1,
                Err(source) => return Err(RegistryError::Io { path, source }),
            }
        };
        let cleanup = |e: RegistryError| {
            let _ = std::fs::remove_file(&path);
            e
        };
        file.write_all(bytes)
            .and_then(|_| file.sync_all())
            .map_err(|source| {
                cleanup(RegistryError::Io {
                    path: path.clone(),
                    source,
                })
            })?;
        drop(file);
        sync_dir(&self.dir).map_err(|source| {
            cleanup(RegistryError::Io {
                path: self.dir.clone(),
                source,
            })
        })?;
        iart_infer::load_policy(&path, Backend::Tract).map_err(|source| {
            cleanup(RegistryError::Load {
                path: path.clone(),
                action: "registered",
                source: Box::new(source),
            })
        })?;
        let entry = Entry {
            version,
            file: format!("v{version}.onnx"),
            sha256: sha256_hex(bytes),
            created_unix: now_unix(),
            kind: kind.to_string(),
            parent,
            info,
            evaluation: None,
        };
        let _lock = self.lock().map_err(cleanup)?;
        let mut manifest = self.manifest().map_err(cleanup)?;
        manifest.models.push(entry.clone());
        manifest.models.sort_by_key(|e| e.version);
        self.save(&manifest).map_err(cleanup)?;
        Ok(entry)
    }

    /// Checks that `entry`'s file is unchanged and loads, then makes it current.
    fn switch_to(
        &self,
        manifest: &mut Manifest,
        entry: &Entry,
        action: &str,
    ) -> Result<(), RegistryError> {
        let path = self.path_of(&entry.file);
        let bytes = std::fs::read(&path).map_err(|source| RegistryError::Io {
            path: path.clone(),
            source,
        })?;
        let found = sha256_hex(&bytes);
        if found != entry.sha256 {
            return Err(RegistryError::Changed {
                path,
                expected: entry.sha256.clone(),
                found,
            });
        }
        iart_infer::load_policy(&path, Backend::Tract).map_err(|source| RegistryError::Load {
            path: path.clone(),
            action: "promoted",
            source: Box::new(source),
        })?;
        // The manifest first: if the switch of `current` then fails, the history names a model that is
        // not current yet, which the next promote or rollback overwrites; the server only reads `current`.
        manifest.history.push(Switch {
            file: entry.file.clone(),
            action: action.to_string(),
            at_unix: now_unix(),
        });
        self.save(manifest)?;
        let path = self.dir.join(CURRENT_FILE);
        atomic_write(&path, format!("{}\n", entry.file).as_bytes())
            .map_err(|source| RegistryError::Io { path, source })
    }

    /// Makes `version` the current model (after checking that its file loads and is unchanged).
    pub fn promote(&self, version: u32) -> Result<Entry, RegistryError> {
        let _lock = self.lock()?;
        let mut m = self.manifest()?;
        let entry = m.models[self.index_of(&m, version)?].clone();
        self.switch_to(&mut m, &entry, "promote")?;
        Ok(entry)
    }

    /// Makes the previously current model current again; returns it.
    pub fn rollback(&self) -> Result<Entry, RegistryError> {
        let _lock = self.lock()?;
        let mut m = self.manifest()?;
        let current = self.current()?;
        // Drop the present model's entries at the top of the stack, then the one below is the target.
        let mut stack = m.history.clone();
        while stack
            .last()
            .map(|s| Some(&s.file) == current.as_ref())
            .unwrap_or(false)
        {
            stack.pop();
        }
        let target = stack
            .last()
            .cloned()
            .ok_or_else(|| RegistryError::NoRollback(self.patient.clone()))?;
        let entry = m
            .models
            .iter()
            .find(|e| e.file == target.file)
            .cloned()
            .ok_or_else(|| RegistryError::NoRollback(self.patient.clone()))?;
        stack.pop();
        m.history = stack;
        self.switch_to(&mut m, &entry, "rollback")?;
        Ok(entry)
    }

    /// Stores an evaluation with `version`.
    pub fn set_evaluation(
        &self,
        version: u32,
        evaluation: serde_json::Value,
    ) -> Result<(), RegistryError> {
        let _lock = self.lock()?;
        let mut m = self.manifest()?;
        let i = self.index_of(&m, version)?;
        m.models[i].evaluation = Some(evaluation);
        self.save(&m)
    }
}

fn known(m: &Manifest) -> String {
    if m.models.is_empty() {
        "none".into()
    } else {
        m.models
            .iter()
            .map(|e| format!("v{}", e.version))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

pub mod cli;
