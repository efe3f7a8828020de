//! Model selection, caching and off-reactor inference for the assist server: resolves HELLO's `model`
//! (or the patient's current model, or the shipped default) to a file safely inside the models directory,
//! loads each model once (cached by the sha-256 of its file, bounded by memory, never per STATE), and
//! scores windows on a pool of inference threads shared by every model ([`InferencePool`]): a worker
//! drains up to `max_batch` pending windows from every session, makes one `predict` call per model among
//! them, and answers each request through a oneshot channel. Models load on [`Loader`] threads of lower
//! priority than the sessions, so patients connecting in numbers do not hold up those already running.
//!
//! Which file serves a HELLO is `iart_data::layout`'s rule ([`resolve_with`]); the cache serves
//! [`EMBEDDED_DEFAULT`] where the models directory has no default, unless `iart serve
//! --no-embedded-default` turns that off.

use std::borrow::Cow;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{mpsc as std_mpsc, Arc, Mutex as StdMutex};
use std::time::SystemTime;

use tokio::sync::oneshot;
use tracing::{debug, error, info};

use iart_data::layout::{resolve_with, Resolved, EMBEDDED_DEFAULT};
use iart_infer::load_policy_bytes;
use iart_model::{Backend, ModelMeta, Policy, WindowStream};

/// One window to score, the model to score it on, and where to send the answer.
struct Request {
    policy: Arc<dyn Policy>,
    /// `window × 7` raw floats, oldest first.
    window: Vec<f32>,
    /// The session waiting for the probability (or the model's error message).
    reply: oneshot::Sender<Result<f32, String>>,
}

/// The server's inference threads, shared by every model: each worker takes what is queued (up to
/// `max_batch` windows), groups the windows by model, and makes one `predict` call per model. So a
/// hundred patients with a hundred models need no more threads than one patient, and windows that share
/// a model are batched within one turn. Cloning is cheap; the workers exit when the last clone drops.
#[derive(Clone)]
pub struct InferencePool {
    tx: std_mpsc::Sender<Request>,
    threads: usize,
}

/// A model shared by more sessions than this goes to the pool, where their windows batch.
pub const INLINE_MAX_SHARING: usize = 4;

impl std::fmt::Debug for InferencePool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InferencePool")
            .field("threads", &self.threads)
            .finish_non_exhaustive()
    }
}

impl InferencePool {
    /// Starts `threads` workers (at least one), each scoring up to `max_batch` windows per turn.
    pub fn start(threads: usize, max_batch: usize) -> std::io::Result<Self> {
        let threads = threads.max(1);
        let (tx, rx) = std_mpsc::channel::<Request>();
        let rx = Arc::new(StdMutex::new(rx));
        for k in 0..threads {
            let rx = rx.clone();
            std::thread::Builder::new()
                .name(format!("iart-infer-{k}"))
                .spawn(move || worker(rx, max_batch.max(1)))?;
        }
        Ok(InferencePool { tx, threads })
    }

    /// Worker threads.
    pub fn threads(&self) -> usize {
        self.threads
    }
}

/// A job for the [`Loader`].
type LoadJob = Box<dyn FnOnce() + Send>;

/// The threads that load models (parse, plan, and check against tract: tens of ms of CPU each), apart
/// from the runtime's workers and its blocking pool, at most `threads` loads at a time and, on Linux, at a
/// lower scheduling priority (nice +[`LOAD_NICE`]). So when many patients connect at once, their models
/// load on the CPU the running sessions leave, instead of hundreds of blocking-pool threads each taking
/// an equal share of the cores from the workers that answer every STATE. Cloning is cheap; the threads
/// exit when the last clone drops.
#[derive(Clone)]
pub struct Loader {
    tx: std_mpsc::Sender<LoadJob>,
    threads: usize,
}

/// How much lower than the server's the loader threads' scheduling priority is (Linux `nice`).
pub const LOAD_NICE: i32 = 10;

/// The default number of loader threads: one per core (at their lower priority they take only what the
/// sessions leave).
pub fn default_load_threads() -> usize {
    default_inference_threads()
}

impl std::fmt::Debug for Loader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Loader")
            .field("threads", &self.threads)
            .finish_non_exhaustive()
    }
}

impl Loader {
    /// Starts `threads` loader threads (at least one).
    pub fn start(threads: usize) -> std::io::Result<Self> {
        let threads = threads.max(1);
        let (tx, rx) = std_mpsc::channel::<LoadJob>();
        let rx = Arc::new(StdMutex::new(rx));
        for k in 0..threads {
            let rx = rx.clone();
            std::thread::Builder::new()
                .name(format!("iart-load-{k}"))
                .spawn(move || {
                    lower_priority();
                    loop {
                        let job = {
                            let Ok(rx) = rx.lock() else { return };
                            match rx.recv() {
                                Ok(job) => job,
                                Err(_) => return, // every clone dropped
                            }
                        };
                        job();
                    }
                })?;
        }
        Ok(Loader { tx, threads })
    }

    /// Loader threads.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Runs `f` on a loader thread and waits for its result; a panic in `f` is an error, and the
    /// thread goes on with the next job.
    pub async fn run<T: Send + 'static>(
        &self,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, String> {
        let (reply, rx) = oneshot::channel();
        let job: LoadJob = Box::new(move || {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))
                .map_err(|_| "the model load panicked".to_string());
            let _ = reply.send(r);
        });
        self.tx
            .send(job)
            .map_err(|_| "the model loader has stopped".to_string())?;
        rx.await
            .map_err(|_| "the model loader dropped the load".to_string())?
    }
}

/// Lowers the calling thread's scheduling priority by [`LOAD_NICE`] (Linux: `setpriority` on the
/// thread's id changes that thread alone); elsewhere, or if it is refused, the thread keeps its priority.
fn lower_priority() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: plain syscalls on the calling thread's own id; no memory is passed.
        let r = unsafe {
            let tid = libc::gettid() as libc::id_t;
            let now = libc::getpriority(libc::PRIO_PROCESS, tid);
            libc::setpriority(libc::PRIO_PROCESS, tid, now + LOAD_NICE)
        };
        if r != 0 {
            debug!(
                "model loader keeps its priority: {}",
                std::io::Error::last_os_error()
            );
        }
    }
}

/// Sessions one core serves with per-patient models of `iart train`'s shape (a 5 × 16 committee on 60-sample
/// windows) at 30 Hz, kept at about 60 % of the core for latency (measured; see the README's figures).
pub const SESSIONS_PER_CORE: usize = 230;

/// The default session limit: what this machine's cores serve ([`SESSIONS_PER_CORE`] each).
pub fn default_max_sessions() -> usize {
    SESSIONS_PER_CORE * default_inference_threads()
}

/// The default number of inference threads: one per core.
pub fn default_inference_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// A loaded model shared by every session that uses it; cloning is cheap.
#[derive(Clone)]
pub struct ModelHandle {
    inner: Arc<HandleInner>,
}

struct HandleInner {
    /// The file's name relative to the models directory.
    name: String,
    /// The model (its id, `<stem>@<sha prefix>`, goes into WELCOME and the sidecar).
    policy: Arc<dyn Policy>,
    /// Where its windows are scored.
    pool: InferencePool,
}

impl ModelHandle {
    /// `policy`, known as `name`, scored on `pool`.
    pub fn new(policy: Arc<dyn Policy>, name: String, pool: InferencePool) -> Self {
        ModelHandle {
            inner: Arc::new(HandleInner { name, policy, pool }),
        }
    }

    /// The policy id.
    pub fn id(&self) -> &str {
        self.inner.policy.id()
    }

    /// The file's path relative to the models directory.
    pub fn name(&self) -> &str {
        &self.inner.name
    }

    /// The model's metadata.
    pub fn meta(&self) -> &ModelMeta {
        self.inner.policy.meta()
    }

    /// The engine that runs it.
    pub fn backend(&self) -> Backend {
        self.inner.policy.backend()
    }

    /// Whether [`ModelHandle::infer`] would score a window on the caller's task now.
    pub fn scores_inline(&self) -> bool {
        // The cache holds one reference and every session's handle one more.
        let sharing = Arc::strong_count(&self.inner.policy).saturating_sub(1);
        sharing <= INLINE_MAX_SHARING && self.inner.policy.backend() == Backend::Native
    }

    /// A stream of a new session's windows ([`Policy::stream`]) when the model is scored on the
    /// session's task (a native model at most [`INLINE_MAX_SHARING`] sessions share): each decision then
    /// advances the state the engine kept by the new sample, as one batch of the window's overlapping
    /// windows, instead of recomputing the window. `None` otherwise: the pool batches across sessions.
    pub fn stream(&self) -> Option<Box<dyn WindowStream>> {
        if self.scores_inline() {
            self.inner.policy.clone().stream()
        } else {
            None
        }
    }

    /// Feeds one accepted sample to the session's `stream`: P(assist) once its window is full, or the
    /// message of a panic (logged), after which the caller should drop the stream.
    pub fn push_stream(
        &self,
        stream: &mut dyn WindowStream,
        sample: &[f32; 7],
    ) -> Result<Option<f32>, String> {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| stream.push(sample))).map_err(
            |_| {
                let msg = "model panicked during a streamed step".to_string();
                error!(model = self.id(), "inference failed: {msg}");
                msg
            },
        )
    }

    /// Scores one window. A native model (tens of µs) that at most [`INLINE_MAX_SHARING`] sessions share,
    /// so that its windows would not batch anyway, is scored right here, however many sessions the
    /// server holds: that saves the two thread hand-offs that dominate a lone session's latency, and a
    /// patient's own model's CPU when the cores are full (the hand-offs are then a fifth of the work).
    /// Otherwise the window goes to the pool, where it can share a `predict` with other sessions'
    /// windows, and the session's task only waits on a oneshot.
    pub async fn infer(&self, window: Vec<f32>) -> Result<f32, String> {
        if self.scores_inline() {
            let policy = &*self.inner.policy;
            if let Some(msg) = length_error(window.len(), policy) {
                return Err(msg);
            }
            return checked_predict(policy, &window, 1).map(|p| p[0]);
        }
        let (reply, rx) = oneshot::channel();
        let policy = self.inner.policy.clone();
        self.inner
            .pool
            .tx
            .send(Request {
                policy,
                window,
                reply,
            })
            .map_err(|_| "inference worker has stopped".to_string())?;
        rx.await
            .map_err(|_| "inference worker dropped the request (it panicked?)".to_string())?
    }
}

/// The worker loop: block for one request, drain up to `max_batch - 1` more, then one `predict` per
/// model among them, and reply to all.
fn worker(rx: Arc<StdMutex<std_mpsc::Receiver<Request>>>, max_batch: usize) {
    let mut batch: Vec<Request> = Vec::with_capacity(max_batch);
    let mut group: Vec<Request> = Vec::with_capacity(max_batch);
    let mut input: Vec<f32> = Vec::new();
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
        while !batch.is_empty() {
            // The first request's model, and every other request for the same model, in arrival order.
            let key = Arc::as_ptr(&batch[0].policy) as *const ();
            let mut i = 0;
            while i < batch.len() {
                if Arc::as_ptr(&batch[i].policy) as *const () == key {
                    group.push(batch.remove(i));
                } else {
                    i += 1;
                }
            }
            score(&mut group, &mut input);
        }
    }
    debug!("inference worker exiting");
}

/// One `predict` for `group` (requests for one model), replying to each; empties `group`.
fn score(group: &mut Vec<Request>, input: &mut Vec<f32>) {
    let policy = group[0].policy.clone();
    // A request of the wrong length would poison the whole call; answer it alone.
    group.retain_mut(|r| match length_error(r.window.len(), &*policy) {
        None => true,
        Some(msg) => {
            let (tx, _) = oneshot::channel();
            let _ = std::mem::replace(&mut r.reply, tx).send(Err(msg));
            false
        }
    });
    if group.is_empty() {
        return;
    }
    input.clear();
    for r in group.iter() {
        input.extend_from_slice(&r.window);
    }
    let result = checked_predict(&*policy, input, group.len());
    match result {
        Ok(p) => {
            for (r, p) in group.drain(..).zip(p) {
                let _ = r.reply.send(Ok(p));
            }
        }
        Err(msg) => {
            for r in group.drain(..) {
                let _ = r.reply.send(Err(msg.clone()));
            }
        }
    }
}

/// The message for a window of `len` floats that `policy` cannot score, if it cannot.
fn length_error(len: usize, policy: &dyn Policy) -> Option<String> {
    let window_len = policy.meta().window_len();
    (len != window_len).then(|| format!("window has {len} floats, model needs {window_len}"))
}

/// One `predict` of `n` windows; an error, a wrong number of outputs or a panic becomes the message every
/// session in the call gets (and is logged once).
fn checked_predict(policy: &dyn Policy, input: &[f32], n: usize) -> Result<Vec<f32>, String> {
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| policy.predict(input)));
    let result = match result {
        Ok(Ok(p)) if p.len() == n => Ok(p),
        Ok(Ok(p)) => Err(format!(
            "model returned {} probabilities for {n} windows",
            p.len()
        )),
        Ok(Err(e)) => Err(e.to_string()),
        Err(_) => Err("model panicked during predict".to_string()),
    };
    if let Err(msg) = &result {
        error!(model = policy.id(), n, "inference failed: {msg}");
    }
    result
}

/// A cached model: the policy, what it costs, and when a session last asked for it.
struct Entry {
    policy: Arc<dyn Policy>,
    bytes: usize,
    last_used: u64,
}

/// What the cache holds: loaded models by the sha-256 of their file, which file (and modification time)
/// each path last resolved to, and the loads under way, so two HELLOs for one new model load it once.
#[derive(Default)]
struct CacheState {
    by_hash: HashMap<[u8; 32], Entry>,
    /// path → (mtime, hash) as last read, so an unchanged file is not read again.
    paths: HashMap<PathBuf, (Option<SystemTime>, [u8; 32])>,
    /// hash → the load in progress.
    loading: HashMap<[u8; 32], Arc<tokio::sync::OnceCell<Arc<dyn Policy>>>>,
    /// Sum of `Entry::bytes`.
    total_bytes: usize,
    /// Counter for `last_used`.
    clock: u64,
}

impl CacheState {
    fn touch(&mut self, hash: &[u8; 32]) -> Option<Arc<dyn Policy>> {
        self.clock += 1;
        let now = self.clock;
        self.by_hash.get_mut(hash).map(|e| {
            e.last_used = now;
            e.policy.clone()
        })
    }

    /// Drops least recently used models until the total is within `limit` (the newest always stays).
    /// Sessions that hold an evicted model keep it; the next HELLO for it loads it again.
    fn evict_to(&mut self, limit: usize) -> Vec<String> {
        let mut evicted = Vec::new();
        while self.total_bytes > limit && self.by_hash.len() > 1 {
            let Some((&hash, _)) = self.by_hash.iter().min_by_key(|(_, e)| e.last_used) else {
                break;
            };
            if let Some(e) = self.by_hash.remove(&hash) {
                self.total_bytes -= e.bytes;
                self.paths.retain(|_, (_, h)| *h != hash);
                evicted.push(e.policy.id().to_string());
            }
        }
        evicted
    }
}

/// Loaded models, by content, bounded by memory (least recently used first out), reloaded when a file
/// changes on disk; loads run outside the cache's lock, so a HELLO for a loaded model never waits behind
/// another model's load.
pub struct ModelCache {
    /// Where model names are resolved.
    models_dir: PathBuf,
    /// native, tract or ONNX Runtime.
    backend: Backend,
    /// Largest batch one `predict` call gets.
    max_batch: usize,
    /// Inference worker threads (for every model together).
    threads: usize,
    /// Most bytes of model files held at once.
    max_bytes: usize,
    /// Serve [`EMBEDDED_DEFAULT`] where the models directory has no default.
    embedded_default: bool,
    /// Started at the first load.
    pool: StdMutex<Option<InferencePool>>,
    /// Loader threads; started at the first load that needs them.
    load_threads: usize,
    loader: StdMutex<Option<Loader>>,
    state: StdMutex<CacheState>,
}

/// Default bound of the model cache: the summed size of the model files it holds.
pub const DEFAULT_CACHE_BYTES: usize = 256 << 20;

impl ModelCache {
    /// An empty cache.
    pub fn new(models_dir: PathBuf, backend: Backend, max_batch: usize, threads: usize) -> Self {
        ModelCache {
            models_dir,
            backend,
            max_batch,
            threads,
            max_bytes: DEFAULT_CACHE_BYTES,
            embedded_default: true,
            pool: StdMutex::new(None),
            load_threads: default_load_threads(),
            loader: StdMutex::new(None),
            state: StdMutex::new(CacheState::default()),
        }
    }

    /// The same cache, loading at most `threads` models at once (at least one).
    pub fn with_load_threads(mut self, threads: usize) -> Self {
        self.load_threads = threads.max(1);
        self
    }

    /// The same cache, refusing (ERROR 3) instead of serving the embedded default when the models
    /// directory has none.
    pub fn without_embedded_default(mut self) -> Self {
        self.embedded_default = false;
        self
    }

    /// The same cache, holding at most `bytes` of model files.
    pub fn with_max_bytes(mut self, bytes: usize) -> Self {
        self.max_bytes = bytes;
        self
    }

    /// An empty cache configured from a [`super::ServerConfig`].
    pub fn for_config(c: &super::ServerConfig) -> Self {
        let cache = Self::new(
            c.models_dir.clone(),
            c.backend,
            c.max_batch,
            c.inference_threads,
        )
        .with_max_bytes(c.model_cache_bytes)
        .with_load_threads(c.load_threads);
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

    /// Whether the file at `path` was loaded and is still held.
    pub fn is_cached(&self, path: &Path) -> bool {
        let s = self.lock_state();
        s.paths
            .get(path)
            .is_some_and(|(_, h)| s.by_hash.contains_key(h))
    }

    /// Models held, and the summed size of their files.
    pub fn held(&self) -> (usize, usize) {
        let s = self.lock_state();
        (s.by_hash.len(), s.total_bytes)
    }

    /// The models directory.
    pub fn models_dir(&self) -> &Path {
        &self.models_dir
    }

    fn lock_state(&self) -> std::sync::MutexGuard<'_, CacheState> {
        // A panic while holding the lock cannot leave the maps inconsistent in a way that matters more
        // than refusing every later HELLO would.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn pool(&self) -> Result<InferencePool, String> {
        let mut pool = self.pool.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(p) = &*pool {
            return Ok(p.clone());
        }
        let p = InferencePool::start(self.threads, self.max_batch)
            .map_err(|e| format!("cannot start inference workers: {e}"))?;
        *pool = Some(p.clone());
        Ok(p)
    }

    fn loader(&self) -> Result<Loader, String> {
        let mut loader = self.loader.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(l) = &*loader {
            return Ok(l.clone());
        }
        let l = Loader::start(self.load_threads)
            .map_err(|e| format!("cannot start the model loader: {e}"))?;
        *loader = Some(l.clone());
        Ok(l)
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
        let file = read_model(&resolved).await?;
        self.hold(
            &resolved,
            file.mtime,
            file.hash,
            file.bytes.len(),
            policy.clone(),
        );
        Ok(ModelHandle::new(policy, resolved.name, self.pool()?))
    }

    fn hold(
        &self,
        resolved: &Resolved,
        mtime: Option<SystemTime>,
        hash: [u8; 32],
        bytes: usize,
        policy: Arc<dyn Policy>,
    ) {
        let mut s = self.lock_state();
        s.paths.insert(resolved.path.clone(), (mtime, hash));
        if s.by_hash.contains_key(&hash) {
            s.touch(&hash);
            return;
        }
        s.clock += 1;
        let last_used = s.clock;
        s.by_hash.insert(
            hash,
            Entry {
                policy,
                bytes,
                last_used,
            },
        );
        s.total_bytes += bytes;
        for id in s.evict_to(self.max_bytes) {
            info!(model = %id, "model cache full: least recently used model released");
        }
    }

    /// Loads (or reuses) a resolved model file.
    pub async fn load(&self, resolved: Resolved) -> Result<ModelHandle, String> {
        let mtime = modified(&resolved);
        // Fast path: the path was read before, its file has not changed, and the model is still held.
        let known = {
            let mut s = self.lock_state();
            match s.paths.get(&resolved.path).copied() {
                Some((t, hash)) if t == mtime => s.touch(&hash),
                _ => None,
            }
        };
        if let Some(policy) = known {
            return Ok(ModelHandle::new(policy, resolved.name, self.pool()?));
        }
        let ModelFile { mtime, bytes, hash } = read_model(&resolved).await?;
        let size = bytes.len();
        let cell = {
            let mut s = self.lock_state();
            if let Some(policy) = s.touch(&hash) {
                // The same content under another path, or a file touched but not changed.
                s.paths.insert(resolved.path.clone(), (mtime, hash));
                drop(s);
                return Ok(ModelHandle::new(policy, resolved.name, self.pool()?));
            }
            s.loading.entry(hash).or_default().clone()
        };
        let (backend, path) = (self.backend, resolved.path.clone());
        let loader = self.loader()?;
        let loaded = cell
            .get_or_try_init(|| async move {
                loader
                    .run(move || load_policy_bytes(&path, &bytes, backend))
                    .await?
                    .map_err(|e| e.to_string())
            })
            .await;
        self.lock_state().loading.remove(&hash);
        let policy = loaded
            .map_err(|e| format!("cannot load model {:?}: {e}", resolved.name))?
            .clone();
        self.hold(&resolved, mtime, hash, size, policy.clone());
        let m = policy.meta();
        info!(
            model = %resolved.name, id = policy.id(), window = m.window, rate_hz = m.rate_hz,
            threshold = m.threshold, hidden = m.hidden, backend = %policy.backend(), "model loaded"
        );
        Ok(ModelHandle::new(policy, resolved.name, self.pool()?))
    }
}

/// The file's modification time (`None` for the embedded default or an unreadable file); one `stat`.
fn modified(resolved: &Resolved) -> Option<SystemTime> {
    if resolved.embedded {
        return None;
    }
    std::fs::metadata(&resolved.path)
        .and_then(|m| m.modified())
        .ok()
}

/// A model file as read once: its modification time, bytes and their sha-256.
struct ModelFile {
    mtime: Option<SystemTime>,
    bytes: Cow<'static, [u8]>,
    hash: [u8; 32],
}

/// Reads the model's bytes off the reactor; the load then parses exactly the bytes that were hashed.
async fn read_model(resolved: &Resolved) -> Result<ModelFile, String> {
    use sha2::Digest;
    let r = resolved.clone();
    tokio::task::spawn_blocking(move || {
        let mtime = modified(&r);
        let bytes = if r.embedded {
            Cow::Borrowed(EMBEDDED_DEFAULT)
        } else {
            Cow::Owned(
                std::fs::read(&r.path)
                    .map_err(|e| format!("cannot read model {:?}: {e}", r.name))?,
            )
        };
        let hash = sha2::Sha256::digest(&bytes).into();
        Ok(ModelFile { mtime, bytes, hash })
    })
    .await
    .map_err(|e| format!("model read task failed: {e}"))?
}

#[cfg(test)]
mod cache_tests {
    use super::*;
    use iart_model::{synthetic_windows, write_onnx, LstmWeights};

    fn write_model(dir: &Path, name: &str, seed: u64) -> PathBuf {
        let path = dir.join(name);
        let meta = iart_model::synthetic_meta(8, seed);
        write_onnx(&path, &LstmWeights::random(8, 0.5, seed), &meta).unwrap();
        path
    }

    fn resolved(path: &Path) -> Resolved {
        Resolved::file(
            path.to_path_buf(),
            path.file_name().unwrap().to_string_lossy(),
        )
    }

    /// The calling thread's nice value (Linux; 0 elsewhere).
    fn nice() -> i32 {
        #[cfg(target_os = "linux")]
        // SAFETY: reads the calling thread's own priority.
        unsafe {
            libc::getpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t)
        }
        #[cfg(not(target_os = "linux"))]
        0
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn models_load_on_loader_threads_below_the_sessions_priority_no_more_at_once_than_asked()
    {
        use std::sync::atomic::{AtomicUsize, Ordering};
        let loader = Loader::start(2).unwrap();
        let (now, most) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
        let jobs: Vec<_> = (0..8)
            .map(|_| {
                let (loader, now, most) = (loader.clone(), now.clone(), most.clone());
                tokio::spawn(async move {
                    loader
                        .run(move || {
                            let n = now.fetch_add(1, Ordering::SeqCst) + 1;
                            most.fetch_max(n, Ordering::SeqCst);
                            std::thread::sleep(std::time::Duration::from_millis(20));
                            now.fetch_sub(1, Ordering::SeqCst);
                            (std::thread::current().name().map(String::from), nice())
                        })
                        .await
                })
            })
            .collect();
        let ours = nice();
        for job in jobs {
            let (name, niceness) = job.await.unwrap().unwrap();
            let name = name.unwrap_or_default();
            assert!(name.starts_with("iart-load-"), "ran on {name:?}");
            if cfg!(target_os = "linux") {
                assert_eq!(niceness, (ours + LOAD_NICE).min(19), "nice on {name}");
            }
        }
        let most = most.load(Ordering::SeqCst);
        assert!(
            (1..=2).contains(&most),
            "{most} loads at once on 2 loader threads"
        );
        assert_eq!(nice(), ours, "the caller's priority is left alone");
    }

    #[tokio::test]
    async fn a_load_that_panics_is_an_error_and_the_loader_goes_on_with_the_next() {
        let loader = Loader::start(1).unwrap();
        let err = loader
            .run(|| -> u32 { panic!("bad model") })
            .await
            .unwrap_err();
        assert!(err.contains("panicked"), "{err}");
        assert_eq!(loader.run(|| 7u32).await.unwrap(), 7);
        // The cache loads through its own loader, with the number of threads it was given.
        let d = tempfile::tempdir().unwrap();
        let path = write_model(d.path(), "m.onnx", 3);
        let cache = ModelCache::new(d.path().into(), Backend::Native, 64, 1).with_load_threads(3);
        cache.load(resolved(&path)).await.unwrap();
        assert_eq!(cache.loader().unwrap().threads(), 3);
    }

    #[tokio::test]
    async fn one_pool_thread_answers_interleaved_windows_of_many_models_each_with_its_own_model() {
        let d = tempfile::tempdir().unwrap();
        // tract models always go through the pool.
        let cache = ModelCache::new(d.path().into(), Backend::Tract, 64, 1);
        let mut handles = Vec::new();
        for seed in 0..5 {
            let path = write_model(d.path(), &format!("m{seed}.onnx"), seed);
            handles.push(cache.load(resolved(&path)).await.unwrap());
            assert!(!handles.last().unwrap().scores_inline());
        }
        let windows = synthetic_windows(40, 30, 7);
        let wl = 30 * 7;
        let mut calls = Vec::new();
        for (k, w) in windows.chunks_exact(wl).enumerate() {
            let h = handles[k % handles.len()].clone();
            let w = w.to_vec();
            calls.push(tokio::spawn(async move { h.infer(w).await }));
        }
        for (k, call) in calls.into_iter().enumerate() {
            let got = call.await.unwrap().unwrap();
            let h = &handles[k % handles.len()];
            let want = h
                .inner
                .policy
                .predict(&windows[k * wl..(k + 1) * wl])
                .unwrap()[0];
            assert_eq!(got, want, "window {k} on model {}", h.name());
        }
        assert_eq!(handles[0].inner.pool.threads(), 1);
        let err = handles[0].infer(vec![0.0; 7]).await.unwrap_err();
        assert!(err.contains("window has 7 floats"), "{err}");
    }

    #[tokio::test]
    async fn a_native_model_few_sessions_share_is_scored_inline_and_a_widely_shared_one_on_the_pool(
    ) {
        let d = tempfile::tempdir().unwrap();
        let path = write_model(d.path(), "n.onnx", 8);
        let cache = ModelCache::new(d.path().into(), Backend::Native, 64, 1);
        let first = cache.load(resolved(&path)).await.unwrap();
        assert_eq!(first.backend(), Backend::Native);
        assert!(first.scores_inline(), "one session on an idle server");
        let w = synthetic_windows(1, 30, 3);
        let want = first.inner.policy.predict(&w).unwrap()[0];
        assert_eq!(first.infer(w.clone()).await.unwrap(), want);
        let err = first.infer(vec![0.0; 7]).await.unwrap_err();
        assert!(err.contains("window has 7 floats"), "{err}");
        // More sessions on the same model than INLINE_MAX_SHARING: their windows batch on the pool.
        let mut more = Vec::new();
        for _ in 0..INLINE_MAX_SHARING {
            more.push(cache.load(resolved(&path)).await.unwrap());
        }
        assert!(!first.scores_inline());
        assert_eq!(more[0].infer(w.clone()).await.unwrap(), want);
        drop(more);
        assert!(first.scores_inline(), "the others closed");
    }

    #[tokio::test]
    async fn a_session_on_a_native_model_few_share_streams_its_windows_and_the_stream_agrees_with_predict(
    ) {
        let d = tempfile::tempdir().unwrap();
        let path = write_model(d.path(), "s.onnx", 9);
        let cache = ModelCache::new(d.path().into(), Backend::Native, 64, 1);
        let first = cache.load(resolved(&path)).await.unwrap();
        let mut stream = first
            .stream()
            .expect("a native model one session uses streams");
        // Streams do not count as sessions sharing the model.
        assert!(first.scores_inline());
        let t_len = first.meta().window;
        let samples = synthetic_windows(3, t_len, 4);
        for t in 0..3 * t_len {
            let sample: [f32; 7] = samples[t * 7..t * 7 + 7].try_into().unwrap();
            let got = first.push_stream(stream.as_mut(), &sample).unwrap();
            if t + 1 >= t_len {
                let window = samples[(t + 1 - t_len) * 7..(t + 1) * 7].to_vec();
                assert_eq!(got, Some(first.infer(window).await.unwrap()), "t = {t}");
            } else {
                assert_eq!(got, None, "t = {t}");
            }
        }
        // Widely shared: no stream, the pool batches.
        let mut more = Vec::new();
        for _ in 0..INLINE_MAX_SHARING {
            more.push(cache.load(resolved(&path)).await.unwrap());
        }
        assert!(more[0].stream().is_none());
        // tract has no stream.
        let tract = ModelCache::new(d.path().into(), Backend::Tract, 64, 1);
        assert!(tract
            .load(resolved(&path))
            .await
            .unwrap()
            .stream()
            .is_none());
    }

    #[tokio::test]
    async fn a_full_cache_releases_the_least_recently_used_model_and_loads_it_again_on_demand() {
        let d = tempfile::tempdir().unwrap();
        let paths: Vec<PathBuf> = (0..3)
            .map(|k| write_model(d.path(), &format!("m{k}.onnx"), k))
            .collect();
        let size = std::fs::metadata(&paths[0]).unwrap().len() as usize;
        let cache =
            ModelCache::new(d.path().into(), Backend::Tract, 64, 1).with_max_bytes(2 * size + 1);
        let held_a = cache.load(resolved(&paths[0])).await.unwrap();
        cache.load(resolved(&paths[1])).await.unwrap();
        // Using m0 again makes m1 the least recently used one.
        cache.load(resolved(&paths[0])).await.unwrap();
        cache.load(resolved(&paths[2])).await.unwrap();
        assert_eq!(cache.held(), (2, 2 * size));
        assert!(cache.is_cached(&paths[0]) && cache.is_cached(&paths[2]));
        assert!(
            !cache.is_cached(&paths[1]),
            "m1 was the least recently used"
        );
        // A session still holding an evicted model keeps scoring on it…
        assert!(held_a.infer(synthetic_windows(1, 30, 1)).await.is_ok());
        // …and the next HELLO for the evicted one loads it again.
        let again = cache.load(resolved(&paths[1])).await.unwrap();
        assert_eq!(again.name(), "m1.onnx");
        assert!(cache.is_cached(&paths[1]));
        assert_eq!(cache.held().0, 2);
    }

    #[tokio::test]
    async fn the_same_model_under_two_names_is_loaded_once_and_a_changed_file_is_reloaded() {
        let d = tempfile::tempdir().unwrap();
        let a = write_model(d.path(), "a.onnx", 3);
        let b = d.path().join("b.onnx");
        std::fs::copy(&a, &b).unwrap();
        let cache = ModelCache::new(d.path().into(), Backend::Native, 64, 1);
        let ha = cache.load(resolved(&a)).await.unwrap();
        let hb = cache.load(resolved(&b)).await.unwrap();
        assert!(Arc::ptr_eq(&ha.inner.policy, &hb.inner.policy));
        assert_eq!((ha.name(), hb.name()), ("a.onnx", "b.onnx"));
        assert_eq!(cache.held().0, 1);
        // A new model written over b (a later modification time) is a different model.
        std::thread::sleep(std::time::Duration::from_millis(20));
        write_model(d.path(), "b.onnx", 4);
        let hb2 = cache.load(resolved(&b)).await.unwrap();
        assert!(!Arc::ptr_eq(&ha.inner.policy, &hb2.inner.policy));
        assert_ne!(ha.id(), hb2.id());
        assert_eq!(cache.held().0, 2);
    }
}
