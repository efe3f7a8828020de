//! The on-disk layout that every tool shares, in one place: patient ids (which name `data/<patient>/` and
//! `models/<patient>/`), a patient's `current` file, the shipped default model (also built into the binary),
//! how a model name resolves to a file safely inside the models directory, and the one durable atomic write
//! (with its last step, [`persist`], for a temporary file a caller has written itself).
//!
//! # Resolution rules
//! - Empty `model`: `models/<patient>/current` (a text file whose first line names a model file in that
//!   directory, e.g. `v3.onnx`) if it exists, else `models/default.onnx`.
//! - Non-empty `model`: one or two `/`-separated components (`default`, `p01/v2`, `p01/v2.onnx`), each of
//!   `[A-Za-z0-9_-][A-Za-z0-9_.-]*`, so neither `..`, absolute paths nor backslashes can appear; `.onnx` is
//!   appended when the last component has no extension. The canonical path must stay inside the canonical
//!   models directory (a symlink pointing out of it is refused).
//! - The shipped default model is also built into the binary ([`EMBEDDED_DEFAULT`], the bytes of
//!   `models/default.onnx` at build time): where `models/default.onnx` is absent, the default resolves to
//!   it, so `iart serve` and `iart demo` work from any folder and after `cargo install`. A file in the
//!   models directory always wins.
//! - Every failure is a message for ERROR 3; nothing is ever invented in place of a missing model.

use std::path::{Path, PathBuf};

/// Longest patient id accepted.
pub const MAX_PATIENT_LEN: usize = 64;

/// Checks a patient id: 1–64 characters of `[A-Za-z0-9_-]`. Because `.` and `/` are excluded, an accepted
/// id is always a single safe path component, so it can name `data/<patient>/` and `models/<patient>/`.
pub fn validate_patient(id: &str) -> Result<(), String> {
    if id.is_empty() {
        return Err("patient id is empty (need 1-64 characters of [A-Za-z0-9_-])".into());
    }
    if id.len() > MAX_PATIENT_LEN {
        return Err(format!(
            "patient id is {} bytes long, at most {MAX_PATIENT_LEN} allowed",
            id.len()
        ));
    }
    if let Some(c) = id
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        return Err(format!(
            "patient id {id:?} contains {c:?}; only [A-Za-z0-9_-] is allowed"
        ));
    }
    Ok(())
}

/// Why a patient's `current` file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum CurrentError {
    /// The file exists but could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The `current` file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Its first line is not a model file name of that directory.
    #[error("{} names {found:?}, which is not a model file name in that directory", path.display())]
    BadName {
        /// The `current` file.
        path: PathBuf,
        /// The first line, trimmed.
        found: String,
    },
}

/// The model file that `<patient_dir>/current` names (its first line, trimmed), `None` when there is no
/// `current` file. The only reader of `current`: the server's resolution and the registry both use it.
pub fn read_current(patient_dir: &Path) -> Result<Option<String>, CurrentError> {
    let path = patient_dir.join(CURRENT_FILE);
    match std::fs::read_to_string(&path) {
        Ok(text) => {
            let file = text.lines().next().unwrap_or("").trim();
            if !valid_component(file) {
                return Err(CurrentError::BadName {
                    path,
                    found: file.to_string(),
                });
            }
            Ok(Some(file.to_string()))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(CurrentError::Io { path, source }),
    }
}

/// File name of the shipped default model inside the models directory.
pub const DEFAULT_MODEL: &str = "default.onnx";
/// File inside `models/<patient>/` naming the patient's current model.
pub const CURRENT_FILE: &str = "current";
/// The shipped default model, built into the binary (see the module doc).
pub static EMBEDDED_DEFAULT: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../models/default.onnx"
));
/// How the embedded default is named in messages, logs and its model id.
pub const EMBEDDED_DEFAULT_NAME: &str = "<built-in>/default.onnx";

/// Whether `c` may name one path component of a model: `[A-Za-z0-9_-][A-Za-z0-9_.-]*`, at most 128
/// bytes, so never `..`, a separator or an absolute path.
pub fn valid_component(c: &str) -> bool {
    let mut chars = c.chars();
    match chars.next() {
        Some(first) if first.is_ascii_alphanumeric() || first == '_' || first == '-' => {}
        _ => return false,
    }
    c.len() <= 128 && chars.all(|ch| ch.is_ascii_alphanumeric() || matches!(ch, '_' | '-' | '.'))
}

fn with_onnx_ext(name: &str) -> String {
    if Path::new(name).extension().is_some() {
        name.to_string()
    } else {
        format!("{name}.onnx")
    }
}

/// A model file chosen for a session.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Resolved {
    /// The file, under the models directory as given in the config.
    pub path: PathBuf,
    /// The same path relative to the models directory, with `/` separators (for logs and the sidecar).
    pub name: String,
    /// The default is absent from the models directory and [`EMBEDDED_DEFAULT`] stands in for it.
    pub embedded: bool,
}

impl Resolved {
    /// A model file of the models directory.
    pub fn file(path: PathBuf, name: impl Into<String>) -> Self {
        Resolved {
            path,
            name: name.into(),
            embedded: false,
        }
    }

    /// The embedded default.
    pub fn embedded_default() -> Self {
        Resolved {
            path: PathBuf::from(EMBEDDED_DEFAULT_NAME),
            name: EMBEDDED_DEFAULT_NAME.into(),
            embedded: true,
        }
    }
}

/// Resolves which model file serves `patient` when HELLO asked for `requested` (see the module doc),
/// the embedded default standing in for a missing `default.onnx`. `patient` must already be valid.
/// Errors are ERROR 3 messages.
pub fn resolve(models_dir: &Path, patient: &str, requested: &str) -> Result<Resolved, String> {
    resolve_with(models_dir, patient, requested, true)
}

/// As [`resolve`]; without `embedded_default` a missing `default.onnx` is an error.
pub fn resolve_with(
    models_dir: &Path,
    patient: &str,
    requested: &str,
    embedded_default: bool,
) -> Result<Resolved, String> {
    let name = if requested.is_empty() {
        match read_current(&models_dir.join(patient)).map_err(|e| e.to_string())? {
            Some(file) => format!("{patient}/{}", with_onnx_ext(&file)),
            None => DEFAULT_MODEL.to_string(),
        }
    } else {
        let parts: Vec<&str> = requested.split('/').collect();
        if parts.len() > 2 || !parts.iter().all(|p| valid_component(p)) {
            return Err(format!(
                "model name {requested:?} is not allowed (use `default`, `<patient>/<name>`; components of \
                 [A-Za-z0-9_.-], no `..`)"
            ));
        }
        let last = with_onnx_ext(parts[parts.len() - 1]);
        if parts.len() == 2 {
            format!("{}/{last}", parts[0])
        } else {
            last
        }
    };
    let path = models_dir.join(&name);
    if !path.is_file() {
        return match (
            name == DEFAULT_MODEL,
            embedded_default,
            requested.is_empty(),
        ) {
            (true, true, _) => Ok(Resolved::embedded_default()),
            (true, false, true) => Err(format!(
                "no model for patient: {} has no `{CURRENT_FILE}` file and no default model {} is \
                 present (train one, or ask for a model by name)",
                models_dir.join(patient).display(),
                path.display()
            )),
            _ => Err(format!(
                "unknown model {name:?}: {} does not exist",
                path.display()
            )),
        };
    }
    let root = models_dir
        .canonicalize()
        .map_err(|e| format!("models dir {}: {e}", models_dir.display()))?;
    let canon = path
        .canonicalize()
        .map_err(|e| format!("model {}: {e}", path.display()))?;
    if !canon.starts_with(&root) {
        return Err(format!(
            "model {name:?} resolves outside the models directory"
        ));
    }
    Ok(Resolved::file(path, name))
}

/// Fsyncs a directory so a rename inside it is durable.
pub fn sync_dir(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

/// The directory a file is in: `path`'s parent, or `.` for a bare file name.
pub fn parent_dir(path: &Path) -> &Path {
    path.parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// Puts the already-written temporary file `tmp` in place as `path` (same directory): fsyncs it, then
/// renames it over `path`. The rename is durable once the directory is synced ([`sync_dir`]), which
/// [`persist`] does; a caller putting several files into one directory renames each with this and syncs
/// the directory once.
pub fn rename_synced(tmp: &Path, path: &Path) -> std::io::Result<()> {
    // Opened for writing: fsync of a read-only handle is not allowed everywhere.
    std::fs::OpenOptions::new()
        .write(true)
        .open(tmp)?
        .sync_all()?;
    std::fs::rename(tmp, path)
}

/// Durably puts the already-written temporary file `tmp` in place as `path` (same directory): fsync,
/// rename, fsync of the directory.
pub fn persist(tmp: &Path, path: &Path) -> std::io::Result<()> {
    rename_synced(tmp, path)?;
    sync_dir(parent_dir(path))
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, then [`persist`] (fsync,
/// rename, fsync dir).
pub fn atomic_write(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = parent_dir(path).join(format!(".{name}.tmp.{}", std::process::id()));
    let result = std::fs::write(&tmp, bytes).and_then(|()| persist(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patient_ids_are_one_to_64_safe_characters_and_never_a_path() {
        for ok in ["a", "P-01_x", &"z".repeat(64)] {
            assert!(validate_patient(ok).is_ok(), "{ok}");
        }
        for bad in [
            "",
            "../x",
            "a/b",
            "a.b",
            ".",
            "..",
            &"z".repeat(65),
            "é",
            "a b",
            "a\0",
            "p\\q",
        ] {
            assert!(validate_patient(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn an_atomic_write_replaces_the_whole_file_and_leaves_no_temporary_behind() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("f.json");
        atomic_write(&p, b"old").unwrap();
        atomic_write(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    #[test]
    fn persisting_a_written_temporary_replaces_the_file_and_a_missing_one_leaves_it_alone() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("m.onnx");
        let tmp = d.path().join(".m.tmp.onnx");
        std::fs::write(&p, b"old").unwrap();
        std::fs::write(&tmp, b"new").unwrap();
        persist(&tmp, &p).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        assert!(!tmp.exists(), "the temporary became the file");
        assert!(persist(&tmp, &p).is_err(), "no temporary to put in place");
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
    }

    #[test]
    fn a_bare_file_name_is_in_the_working_directory() {
        assert_eq!(parent_dir(Path::new("m.onnx")), Path::new("."));
        assert_eq!(parent_dir(Path::new("models/m.onnx")), Path::new("models"));
    }

    #[test]
    fn resolution_is_safe_and_follows_current() {
        let d = tempfile::tempdir().unwrap();
        let m = d.path();
        // No default file: the embedded default stands in, by either name; refused without it.
        assert!(resolve(m, "p1", "").unwrap().embedded);
        assert!(resolve(m, "p1", "default").unwrap().embedded);
        let err = resolve_with(m, "p1", "", false).unwrap_err();
        assert!(err.contains("no default model"), "{err}");
        let err = resolve_with(m, "p1", "default", false).unwrap_err();
        assert!(
            err.contains("unknown model") && err.contains("does not exist"),
            "{err}"
        );
        std::fs::write(m.join("default.onnx"), b"x").unwrap();
        assert!(!resolve(m, "p1", "").unwrap().embedded, "a file wins");
        assert_eq!(resolve(m, "p1", "").unwrap().name, "default.onnx");
        assert_eq!(resolve(m, "p1", "default").unwrap().name, "default.onnx");
        std::fs::create_dir(m.join("p1")).unwrap();
        std::fs::write(m.join("p1/v3.onnx"), b"x").unwrap();
        std::fs::write(m.join("p1/current"), "v3.onnx\n").unwrap();
        assert_eq!(resolve(m, "p1", "").unwrap().name, "p1/v3.onnx");
        assert_eq!(resolve(m, "p1", "p1/v3").unwrap().name, "p1/v3.onnx");
        assert_eq!(resolve(m, "p2", "").unwrap().name, "default.onnx");
        for bad in [
            "../default",
            "p1/../default",
            "/etc/passwd",
            "a/b/c",
            ".hidden",
            "p1\\v3",
            "p1//v3",
            "nope",
        ] {
            assert!(resolve(m, "p1", bad).is_err(), "{bad}");
        }
        std::fs::write(m.join("p1/current"), "../../etc/passwd").unwrap();
        assert!(resolve(m, "p1", "")
            .unwrap_err()
            .contains("not a model file name"));
        std::fs::write(m.join("p1/current"), "v9").unwrap();
        assert!(resolve(m, "p1", "").unwrap_err().contains("does not exist"));
    }
}
