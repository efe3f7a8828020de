//! The ONNX Runtime backend (cargo feature `ort`): loads `libonnxruntime` at run time from
//! `ORT_DYLIB_PATH` (once per process; `scripts/pyenv.sh` prints a usable path), builds one
//! session per model at load time, and answers `predict` in chunks of at most [`ORT_BATCH`]
//! windows through the file's symbolic batch axis.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::environment::Environment;
use ort::session::Session;
use ort::value::TensorRef;

use iart_model::{
    self as model, policy_id, window_count, Backend, ModelError, ModelMeta, Policy, N_FEATURES,
};

/// Environment variable naming the ONNX Runtime shared library.
pub const ORT_DYLIB_ENV: &str = "ORT_DYLIB_PATH";
/// Largest batch handed to one `Session::run`.
pub const ORT_BATCH: usize = 64;

/// The process-wide ONNX Runtime environment and the library it was loaded from.
static ENVIRONMENT: Mutex<Option<(PathBuf, Environment)>> = Mutex::new(None);

/// A model loaded into ONNX Runtime.
pub struct OrtPolicy {
    /// The file, for error messages.
    path: PathBuf,
    /// `<stem>@<sha256 prefix>`.
    id: String,
    /// Parsed and validated metadata.
    meta: ModelMeta,
    /// `Session::run` takes `&mut self`; sessions serialise on this lock.
    session: Mutex<Session>,
}

impl std::fmt::Debug for OrtPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrtPolicy")
            .field("path", &self.path)
            .field("id", &self.id)
            .finish_non_exhaustive()
    }
}

impl OrtPolicy {
    /// Loads `path` with the library named by `ORT_DYLIB_PATH`.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        Self::from_bytes(path, &model::read_file(path)?)
    }

    /// As [`load`](Self::load) for the ONNX file `bytes`; `path` names it in messages and the model id.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, ModelError> {
        let dylib = std::env::var_os(ORT_DYLIB_ENV)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from);
        ort_policy_from_bytes(path, bytes, dylib.as_deref())
    }
}

/// Loads `path` with ONNX Runtime from `dylib` (`None`: the variable was not set).
///
/// ONNX Runtime is loaded once per process; asking for a different library later is an error.
pub fn load_ort_policy(path: &Path, dylib: Option<&Path>) -> Result<OrtPolicy, ModelError> {
    ort_policy_from_bytes(path, &model::read_file(path)?, dylib)
}

fn ort_policy_from_bytes(
    path: &Path,
    bytes: &[u8],
    dylib: Option<&Path>,
) -> Result<OrtPolicy, ModelError> {
    let (_, meta, _) = model::parse(path, bytes)?;
    let env = environment(path, dylib)?;
    let backend_err = |message: String| ModelError::Backend {
        path: path.to_path_buf(),
        backend: Backend::Ort,
        message,
    };
    let session = Session::builder(&env)
        .map_err(|e| backend_err(e.to_string()))?
        .with_intra_threads(1)
        .map_err(|e| backend_err(e.to_string()))?
        .commit_from_memory(bytes)
        .map_err(|e| backend_err(e.to_string()))?;
    Ok(OrtPolicy {
        path: path.to_path_buf(),
        id: policy_id(path, bytes),
        meta,
        session: Mutex::new(session),
    })
}

fn environment(model: &Path, dylib: Option<&Path>) -> Result<Environment, ModelError> {
    let fail = |reason: String| ModelError::OrtLibrary {
        path: model.to_path_buf(),
        reason,
    };
    let Some(dylib) = dylib else {
        return Err(fail(format!(
            "{ORT_DYLIB_ENV} is not set; point it at libonnxruntime.so (`export {ORT_DYLIB_ENV}=$(scripts/pyenv.sh)`)"
        )));
    };
    if !dylib.is_file() {
        return Err(fail(format!(
            "{ORT_DYLIB_ENV}={} does not exist or is not a file",
            dylib.display()
        )));
    }
    let mut guard = ENVIRONMENT
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some((loaded, env)) = guard.as_ref() {
        let same = match (loaded.canonicalize(), dylib.canonicalize()) {
            (Ok(a), Ok(b)) => a == b,
            _ => loaded == dylib,
        };
        if !same {
            return Err(fail(format!(
                "ONNX Runtime is already loaded from {} in this process; cannot also load {ORT_DYLIB_ENV}={}",
                loaded.display(),
                dylib.display()
            )));
        }
        return Ok(env.clone());
    }
    let builder = ort::init_from(dylib).map_err(|e| {
        fail(format!(
            "cannot load {ORT_DYLIB_ENV}={}: {e}",
            dylib.display()
        ))
    })?;
    let env = builder.with_name("iart").build().map_err(|e| {
        fail(format!(
            "ONNX Runtime from {} failed to start: {e}",
            dylib.display()
        ))
    })?;
    *guard = Some((dylib.to_path_buf(), env.clone()));
    Ok(env)
}

impl Policy for OrtPolicy {
    fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    fn id(&self) -> &str {
        &self.id
    }

    fn backend(&self) -> Backend {
        Backend::Ort
    }

    fn predict(&self, windows: &[f32]) -> Result<Vec<f32>, ModelError> {
        let n = window_count(&self.path, &self.meta, windows)?;
        let window_len = self.meta.window_len();
        let err = |e: ort::Error| ModelError::Backend {
            path: self.path.clone(),
            backend: Backend::Ort,
            message: e.to_string(),
        };
        let mut out = Vec::with_capacity(n);
        let mut session = self
            .session
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        for chunk in windows.chunks(ORT_BATCH * window_len) {
            let k = chunk.len() / window_len;
            let input = TensorRef::from_array_view(([k, self.meta.window, N_FEATURES], chunk))
                .map_err(err)?;
            let outputs = session.run(ort::inputs![input]).map_err(err)?;
            let (_, probs) = outputs[0].try_extract_tensor::<f32>().map_err(err)?;
            if probs.len() != k {
                return Err(ModelError::Backend {
                    path: self.path.clone(),
                    backend: Backend::Ort,
                    message: format!("output has {} values for a batch of {k}", probs.len()),
                });
            }
            out.extend_from_slice(probs);
        }
        Ok(out)
    }
}
