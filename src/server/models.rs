//! Model selection, caching and off-reactor inference for the assist server: resolves HELLO's `model`
//! (or the patient's current model, or the shipped default) to a file safely inside the models directory,
//! loads each file once (cached by path and modification time, never per STATE), and runs it on a
//! dedicated batching worker thread that drains up to `max_batch` pending windows from every session,
//! makes one `predict` call for them all, and answers each request through a oneshot channel.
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
//!   models directory always wins; `iart serve --no-embedded-default` refuses instead.
//! - Every failure is a message for ERROR 3; nothing is ever invented in place of a missing model.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{mpsc as std_mpsc, Arc, Mutex as StdMutex};
use std::time::SystemTime;

use tokio::sync::{oneshot, Mutex};
use tracing::{debug, error, info};

use crate::model::{load_policy, load_policy_bytes, Backend, ModelMeta, Policy};

/// File name of the shipped default model inside the models directory.
pub const DEFAULT_MODEL: &str = "default.onnx";
/// File inside `models/<patient>/` naming the patient's current model.
pub const CURRENT_FILE: &str = "current";
/// The shipped default model, built into the binary (see the module doc).
pub static EMBEDDED_DEFAULT: &[u8] =
    include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.onnx"));
/// How the embedded default is named in messages, logs and its model id.
pub const EMBEDDED_DEFAULT_NAME: &str = "<built-in>/default.onnx";

fn valid_component(c: &str) -> bool {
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
fn resolve_with(
    models_dir: &Path,
    patient: &str,
    requested: &str,
    embedded_default: bool,
) -> Result<Resolved, String> {
    let name = if requested.is_empty() {
        let current = models_dir.join(patient).join(CURRENT_FILE);
        match std::fs::read_to_string(&current) {
            Ok(text) => {
                let file = text.lines().next().unwrap_or("").trim();
                if !valid_component(file) {
                    return Err(format!(
                        "{} names {file:?}, which is not a model file name in that directory",
                        current.display()
                    ));
                }
                format!("{patient}/{}", with_onnx_ext(file))
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => DEFAULT_MODEL.to_string(),
            Err(e) => return Err(format!("cannot read {}: {e}", current.display())),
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

/// One window to score, and where to send the answer.
struct Request {
    /// `window × 7` raw floats, oldest first.
    window: Vec<f32>,
    /// The session waiting for the probability (or the model's error message).
    reply: oneshot::Sender<Result<f32, String>>,
}

/// A loaded model shared by every session that uses it; cloning is cheap.
#[derive(Clone)]
pub struct ModelHandle {
    inner: Arc<HandleInner>,
}

struct HandleInner {
    /// `<stem>@<sha prefix>` from the policy, sent in WELCOME and written to the sidecar.
    id: String,
    /// The file's name relative to the models directory.
    name: String,
    /// Window, rate, threshold, rc_max of the model.
    meta: ModelMeta,
    /// Feeds the worker thread(s); when the last handle drops, the workers exit.
    tx: std_mpsc::Sender<Request>,
}

impl ModelHandle {
    /// Starts `threads` batching workers for `policy` (each drains up to `max_batch` requests per call).
    pub fn start(
        policy: Arc<dyn Policy>,
        name: String,
        max_batch: usize,
        threads: usize,
    ) -> std::io::Result<Self> {
        let (tx, rx) = std_mpsc::channel::<Request>();
        let rx = Arc::new(StdMutex::new(rx));
        for k in 0..threads.max(1) {
            let (policy, rx) = (policy.clone(), rx.clone());
            std::thread::Builder::new()
                .name(format!("iart-infer-{}-{k}", policy.id()))
                .spawn(move || worker(policy, rx, max_batch.max(1)))?;
        }
        Ok(ModelHandle {
            inner: Arc::new(HandleInner {
                id: policy.id().to_string(),
                name,
                meta: policy.meta().clone(),
                tx,
            }),
        })
    }

    /// The policy id.
    pub fn id(&self) -> &str {
        &self.inner.id
    }

    /// The file's path relative to the models directory.
    pub fn name(&self) -> &str {
        &self.inner.name
    }

    /// The model's metadata.
    pub fn meta(&self) -> &ModelMeta {
        &self.inner.meta
    }

    /// Scores one window on the worker; the reactor only waits on a oneshot.
    pub async fn infer(&self, window: Vec<f32>) -> Result<f32, String> {
        let (reply, rx) = oneshot::channel();
        self.inner
            .tx
            .send(Request { window, reply })
            .map_err(|_| "inference worker has stopped".to_string())?;
        rx.await
            .map_err(|_| "inference worker dropped the request (it panicked?)".to_string())?
    }
}

/// The worker loop: block for one request, drain up to `max_batch - 1` more, one `predict`, reply to all.
fn worker(
    policy: Arc<dyn Policy>,
    rx: Arc<StdMutex<std_mpsc::Receiver<Request>>>,
    max_batch: usize,
) {
    let window_len = policy.meta().window_len();
    let mut batch: Vec<Request> = Vec::with_capacity(max_batch);
    let mut input: Vec<f32> = Vec::with_capacity(max_batch * window_len);
    loop {
        {
            let Ok(rx) = rx.lock() else { return };
            match rx.recv() {
                Ok(r) => batch.push(r),
                Err(_) => break, // every handle dropped
            }
            while batch.len() < max_batch {
                match rx.try_recv() {
                    Ok(r) => batch.push(r),
                    Err(_) => break,
                }
            }
        }
        // A request of the wrong length would poison the whole batch; answer it alone.
        let mut i = 0;
        while i < batch.len() {
            if batch[i].window.len() == window_len {
                i += 1;
            } else {
                let r = batch.swap_remove(i);
                let msg = format!(
                    "window has {} floats, model needs {window_len}",
                    r.window.len()
                );
                let _ = r.reply.send(Err(msg));
            }
        }
        if batch.is_empty() {
            continue;
        }
        input.clear();
        for r in &batch {
            input.extend_from_slice(&r.window);
        }
        let result =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| policy.predict(&input)));
        let result = match result {
            Ok(Ok(p)) if p.len() == batch.len() => Ok(p),
            Ok(Ok(p)) => Err(format!(
                "model returned {} probabilities for {} windows",
                p.len(),
                batch.len()
            )),
            Ok(Err(e)) => Err(e.to_string()),
            Err(_) => Err("model panicked during predict".to_string()),
        };
        match result {
            Ok(p) => {
                for (r, p) in batch.drain(..).zip(p) {
                    let _ = r.reply.send(Ok(p));
                }
            }
            Err(msg) => {
                error!(
                    model = policy.id(),
                    n = batch.len(),
                    "inference failed: {msg}"
                );
                for r in batch.drain(..) {
                    let _ = r.reply.send(Err(msg.clone()));
                }
            }
        }
    }
    debug!(model = policy.id(), "inference worker exiting");
}

/// Loaded models keyed by path, reloaded when the file's modification time changes.
pub struct ModelCache {
    /// Where model names are resolved.
    models_dir: PathBuf,
    /// tract or ONNX Runtime.
    backend: Backend,
    /// Largest batch one `predict` call gets.
    max_batch: usize,
    /// Worker threads per loaded model.
    threads: usize,
    /// Serve [`EMBEDDED_DEFAULT`] where the models directory has no default.
    embedded_default: bool,
    /// path → (mtime when loaded, handle). The async mutex is held across a load so two HELLOs for the
    /// same new model load it once.
    loaded: Mutex<HashMap<PathBuf, (Option<SystemTime>, ModelHandle)>>,
}

impl ModelCache {
    /// An empty cache.
    pub fn new(models_dir: PathBuf, backend: Backend, max_batch: usize, threads: usize) -> Self {
        ModelCache {
            models_dir,
            backend,
            max_batch,
            threads,
            embedded_default: true,
            loaded: Mutex::new(HashMap::new()),
        }
    }

    /// The same cache, refusing (ERROR 3) instead of serving the embedded default when the models
    /// directory has none.
    pub fn without_embedded_default(mut self) -> Self {
        self.embedded_default = false;
        self
    }

    /// An empty cache configured from a [`super::ServerConfig`].
    pub fn for_config(c: &super::ServerConfig) -> Self {
        let cache = Self::new(
            c.models_dir.clone(),
            c.backend,
            c.max_batch,
            c.inference_threads,
        );
        if c.embedded_default {
            cache
        } else {
            cache.without_embedded_default()
        }
    }

    /// Whether the embedded default stands in for a missing `models/default.onnx`.
    pub fn serves_embedded_default(&self) -> bool {
        self.embedded_default
    }

    /// Whether `path` is loaded.
    pub async fn is_cached(&self, path: &Path) -> bool {
        self.loaded.lock().await.contains_key(path)
    }

    /// The models directory.
    pub fn models_dir(&self) -> &Path {
        &self.models_dir
    }

    /// Resolves and loads (or reuses) the model for a HELLO; errors are ERROR 3 messages.
    pub async fn get(&self, patient: &str, requested: &str) -> Result<ModelHandle, String> {
        let dir = self.models_dir.clone();
        let (patient_s, requested_s) = (patient.to_string(), requested.to_string());
        let embedded = self.embedded_default;
        let resolved = tokio::task::spawn_blocking(move || {
            resolve_with(&dir, &patient_s, &requested_s, embedded)
        })
        .await
        .map_err(|e| format!("model resolution task failed: {e}"))??;
        self.load(resolved).await
    }

    /// Installs an already-loaded `policy` as the model for `resolved` (as if it had been loaded from that
    /// file at its current modification time). For start-up preloading and for fault-injection tests that
    /// wrap a real policy.
    pub async fn insert(
        &self,
        resolved: Resolved,
        policy: Arc<dyn Policy>,
    ) -> Result<ModelHandle, String> {
        let mtime = std::fs::metadata(&resolved.path)
            .and_then(|m| m.modified())
            .ok();
        let handle =
            ModelHandle::start(policy, resolved.name.clone(), self.max_batch, self.threads)
                .map_err(|e| format!("cannot start inference worker: {e}"))?;
        self.loaded
            .lock()
            .await
            .insert(resolved.path, (mtime, handle.clone()));
        Ok(handle)
    }

    /// Loads (or reuses) a resolved model file.
    pub async fn load(&self, resolved: Resolved) -> Result<ModelHandle, String> {
        let mtime = std::fs::metadata(&resolved.path)
            .and_then(|m| m.modified())
            .ok();
        let mut loaded = self.loaded.lock().await;
        if let Some((t, h)) = loaded.get(&resolved.path) {
            if *t == mtime {
                return Ok(h.clone());
            }
            info!(model = %resolved.name, "model file changed on disk; reloading");
        }
        let (path, backend, embedded) = (resolved.path.clone(), self.backend, resolved.embedded);
        let policy = tokio::task::spawn_blocking(move || {
            if embedded {
                load_policy_bytes(&path, EMBEDDED_DEFAULT, backend)
            } else {
                load_policy(&path, backend)
            }
        })
        .await
        .map_err(|e| format!("model load task failed: {e}"))?
        .map_err(|e| format!("cannot load model {:?}: {e}", resolved.name))?;
        let handle =
            ModelHandle::start(policy, resolved.name.clone(), self.max_batch, self.threads)
                .map_err(|e| format!("cannot start inference worker: {e}"))?;
        let m = handle.meta();
        info!(
            model = %resolved.name, id = handle.id(), window = m.window, rate_hz = m.rate_hz,
            threshold = m.threshold, hidden = m.hidden, backend = %self.backend, "model loaded"
        );
        loaded.insert(resolved.path, (mtime, handle.clone()));
        Ok(handle)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
