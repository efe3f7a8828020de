//! The training loop: mini-batch Adam over normalised windows, data-parallel across `threads` workers.
//! Each batch is cut into `threads` contiguous parts; every worker runs [`lstm::forward`] and
//! [`lstm::backward`] on its part with its own [`Workspace`] and gradient buffer, the main thread (worker 0)
//! adds the parts and takes the Adam step. Workers are spawned once per run (`std::thread::scope`) and
//! synchronised by two barriers per step, so a step allocates nothing. GEMMs inside a worker are
//! single-threaded (see [`single_threaded_gemm`]); the parallelism is ours.
//!
//! Epoch order is a fresh seeded shuffle of the training windows (as Keras' `shuffle=True`); the last
//! batch of an epoch may be short. The reported training loss of an epoch is the weighted loss over all its
//! batches, `Σ_batches Σ_j w_j (p_j − y_j)² / Σ_all w_j`, with the parameters as they were at each batch
//! (Keras' running epoch loss). Early stopping (`patience`) watches the validation loss when there is a
//! validation set, the training loss otherwise, and restores the best parameters when it stops.

use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::{Barrier, Mutex, RwLock};

use rand::seq::SliceRandom;
use rand::Rng;

use super::lstm::{self, Adam, Dims, Workspace};

/// One epoch's figures, handed to the progress callback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochStats {
    /// 1-based epoch number.
    pub epoch: usize,
    /// Epochs asked for.
    pub epochs: usize,
    /// Weighted training loss of the epoch.
    pub loss: f32,
    /// Weighted loss on the validation windows after the epoch, if there are any.
    pub val_loss: Option<f32>,
}

/// What a run of [`fit`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    /// Training loss per epoch run.
    pub losses: Vec<f32>,
    /// Validation loss per epoch run (empty without validation windows).
    pub val_losses: Vec<f32>,
    /// Epochs run (fewer than asked when early stopping fired).
    pub epochs_run: usize,
    /// 1-based epoch whose parameters were kept when early stopping restored the best ones.
    pub best_epoch: Option<usize>,
}

/// Settings of one run of [`fit`].
#[derive(Debug, Clone, Copy)]
pub struct FitSettings {
    /// Network shape.
    pub dims: Dims,
    /// Epochs.
    pub epochs: usize,
    /// Windows per Adam step.
    pub batch: usize,
    /// Adam learning rate.
    pub lr: f32,
    /// Data-parallel workers (≥ 1).
    pub threads: usize,
    /// Stop after this many epochs without improvement of the monitored loss.
    pub patience: Option<usize>,
}

/// The training data as the loop sees it.
#[derive(Debug, Clone, Copy)]
pub struct FitData<'a> {
    /// `n × T × I` normalised windows.
    pub x: &'a [f32],
    /// `n` targets.
    pub targets: &'a [f32],
    /// `n` sample weights.
    pub weights: &'a [f32],
    /// Indices of the training windows.
    pub train: &'a [usize],
    /// Indices of the validation windows (may be empty).
    pub val: &'a [usize],
    /// Rotation augmentation of the training batches, seeded by this ([`super::augment`]); `None` = off.
    /// Validation windows are never rotated.
    pub rotate_seed: Option<u64>,
    /// The step loss ([`lstm::backward`]): the first fitted step and every window's `[T]` step targets
    /// (`n × T`, NaN where there is none); `None` = the last step only.
    pub steps: Option<(usize, &'a [f32])>,
}

/// Makes `matrixmultiply` single-threaded for this process unless the user set `MATMUL_NUM_THREADS`.
/// matrixmultiply reads that variable once, at its first GEMM, and would otherwise start its own threads
/// inside each of our workers (2 × 2 threads on 2 cores). Call it before the first GEMM of the process.
pub fn single_threaded_gemm() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("MATMUL_NUM_THREADS").is_none() {
            // Edition 2021: safe; std's env lock orders it against other Rust env access.
            std::env::set_var("MATMUL_NUM_THREADS", "1");
        }
    });
}

/// Per-worker buffers.
struct Part {
    ws: Workspace,
    grad: Vec<f32>,
    targets: Vec<f32>,
    weights: Vec<f32>,
    /// The batch's step targets `[B, T]`, when the step loss is on.
    step_y: Vec<f32>,
    loss: f64,
    active: bool,
    panicked: bool,
}

impl Part {
    fn new(dims: Dims, cap: usize) -> Self {
        Part {
            ws: Workspace::new(dims, cap),
            grad: vec![0.0; dims.n_params()],
            targets: Vec::with_capacity(cap),
            weights: Vec::with_capacity(cap),
            step_y: Vec::with_capacity(cap * dims.steps),
            loss: 0.0,
            active: false,
            panicked: false,
        }
    }

    /// Forward + backward on worker `k`'s share of `idx`.
    fn run(&mut self, k: usize, parts: usize, job: &Job, params: &[f32], data: &FitData<'_>) {
        let b = job.idx.len();
        let per = b.div_ceil(parts);
        let (lo, hi) = ((k * per).min(b), ((k + 1) * per).min(b));
        self.active = lo < hi;
        if !self.active {
            return;
        }
        let idx = &job.idx[lo..hi];
        self.ws.load(data.x, idx);
        if let Some(seed) = data.rotate_seed {
            self.ws.rotate_loaded(idx.len(), |j| {
                super::augment::rotation(seed, job.step, idx[j] as u64)
            });
        }
        lstm::forward(params, &mut self.ws, idx.len());
        self.targets.clear();
        self.weights.clear();
        self.targets.extend(idx.iter().map(|&i| data.targets[i]));
        self.weights.extend(idx.iter().map(|&i| data.weights[i]));
        let steps = data.steps.map(|(from, all)| {
            let t = self.ws.dims().steps;
            self.step_y.clear();
            for &i in idx {
                self.step_y.extend_from_slice(&all[i * t..(i + 1) * t]);
            }
            lstm::StepTargets {
                from,
                y: &self.step_y,
            }
        });
        self.loss = lstm::backward(
            params,
            &mut self.ws,
            idx.len(),
            &self.targets,
            &self.weights,
            job.inv_wsum,
            steps,
            &mut self.grad,
        );
    }
}

/// The batch the workers are asked to process.
struct Job {
    idx: Vec<usize>,
    /// Adam steps taken before this batch (keys the augmentation).
    step: u64,
    inv_wsum: f32,
    stop: bool,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Weighted loss of the windows `idx` under `params` (single-threaded forward passes in `ws`).
pub fn eval_loss(params: &[f32], ws: &mut Workspace, data: &FitData<'_>, idx: &[usize]) -> f32 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for chunk in idx.chunks(ws.capacity()) {
        ws.load(data.x, chunk);
        let p = lstm::forward(params, ws, chunk.len());
        for (pj, &i) in p.iter().zip(chunk) {
            let e = (pj - data.targets[i]) as f64;
            num += data.weights[i] as f64 * e * e;
            den += data.weights[i] as f64;
        }
    }
    if den > 0.0 {
        (num / den) as f32
    } else {
        0.0
    }
}

/// Trains `params` in place. `progress` is called after every epoch.
pub fn fit<R: Rng>(
    params: &mut Vec<f32>,
    data: &FitData<'_>,
    s: &FitSettings,
    rng: &mut R,
    progress: &mut dyn FnMut(&EpochStats),
) -> FitReport {
    let threads = s.threads.max(1);
    let batch = s.batch.max(1);
    assert!(!data.train.is_empty(), "fit: no training windows");
    single_threaded_gemm();
    let part_cap = batch.div_ceil(threads);
    let parts: Vec<Mutex<Part>> = (0..threads)
        .map(|_| Mutex::new(Part::new(s.dims, part_cap)))
        .collect();
    let job = RwLock::new(Job {
        idx: Vec::with_capacity(batch),
        step: 0,
        inv_wsum: 1.0,
        stop: false,
    });
    let shared = RwLock::new(std::mem::take(params));
    let start = Barrier::new(threads);
    let done = Barrier::new(threads);
    let mut eval_ws = Workspace::new(s.dims, batch.max(64));

    let report = std::thread::scope(|scope| {
        for k in 1..threads {
            let (parts, job, shared, start, done) = (&parts, &job, &shared, &start, &done);
            scope.spawn(move || loop {
                start.wait();
                {
                    let job = job.read().unwrap_or_else(|e| e.into_inner());
                    if job.stop {
                        break;
                    }
                    let params = shared.read().unwrap_or_else(|e| e.into_inner());
                    let mut part = lock(&parts[k]);
                    let r = catch_unwind(AssertUnwindSafe(|| {
                        part.run(k, threads, &job, &params, data)
                    }));
                    part.panicked = r.is_err();
                }
                done.wait();
            });
        }
        // Releases the workers (waiting at `start`) however the loop below ends.
        struct Stop<'a> {
            job: &'a RwLock<Job>,
            start: &'a Barrier,
        }
        impl Drop for Stop<'_> {
            fn drop(&mut self) {
                self.job.write().unwrap_or_else(|e| e.into_inner()).stop = true;
                self.start.wait();
            }
        }
        let _stop = Stop {
            job: &job,
            start: &start,
        };

        let mut order: Vec<usize> = data.train.to_vec();
        let mut grad = vec![0.0f32; s.dims.n_params()];
        let mut adam = Adam::new(s.dims.n_params(), s.lr);
        let mut report = FitReport {
            losses: Vec::with_capacity(s.epochs),
            val_losses: Vec::with_capacity(if data.val.is_empty() { 0 } else { s.epochs }),
            epochs_run: 0,
            best_epoch: None,
        };
        let mut best: Option<(f32, usize, Vec<f32>)> = None;
        let mut since_best = 0usize;
        for epoch in 1..=s.epochs {
            order.shuffle(rng);
            let (mut num, mut den) = (0.0f64, 0.0f64);
            for chunk in order.chunks(batch) {
                let wsum: f64 = chunk.iter().map(|&i| data.weights[i] as f64).sum();
                {
                    let mut j = job.write().unwrap_or_else(|e| e.into_inner());
                    j.idx.clear();
                    j.idx.extend_from_slice(chunk);
                    j.inv_wsum = (1.0 / wsum) as f32;
                    j.step += 1;
                }
                start.wait();
                let main = {
                    let j = job.read().unwrap_or_else(|e| e.into_inner());
                    let params = shared.read().unwrap_or_else(|e| e.into_inner());
                    let mut part = lock(&parts[0]);
                    catch_unwind(AssertUnwindSafe(|| part.run(0, threads, &j, &params, data)))
                };
                done.wait();
                if let Err(p) = main {
                    resume_unwind(p);
                }
                let mut first = true;
                let mut batch_loss = 0.0f64;
                for part in &parts {
                    let part = lock(part);
                    assert!(!part.panicked, "a training worker panicked");
                    if !part.active {
                        continue;
                    }
                    batch_loss += part.loss;
                    if first {
                        grad.copy_from_slice(&part.grad);
                        first = false;
                    } else {
                        for (g, x) in grad.iter_mut().zip(&part.grad) {
                            *g += x;
                        }
                    }
                }
                num += batch_loss * wsum;
                den += wsum;
                let mut params = shared.write().unwrap_or_else(|e| e.into_inner());
                adam.step(&mut params, &grad);
            }
            let loss = (num / den) as f32;
            let params = shared.read().unwrap_or_else(|e| e.into_inner());
            let val_loss =
                (!data.val.is_empty()).then(|| eval_loss(&params, &mut eval_ws, data, data.val));
            report.losses.push(loss);
            if let Some(v) = val_loss {
                report.val_losses.push(v);
            }
            report.epochs_run = epoch;
            progress(&EpochStats {
                epoch,
                epochs: s.epochs,
                loss,
                val_loss,
            });
            if let Some(patience) = s.patience {
                let monitored = val_loss.unwrap_or(loss);
                if best.as_ref().is_none_or(|(b, _, _)| monitored < *b) {
                    match best.as_mut() {
                        Some(b) => {
                            b.0 = monitored;
                            b.1 = epoch;
                            b.2.copy_from_slice(&params);
                        }
                        None => best = Some((monitored, epoch, params.clone())),
                    }
                    since_best = 0;
                } else {
                    since_best += 1;
                    if since_best >= patience {
                        break;
                    }
                }
            }
        }
        if let Some((_, epoch, p)) = best {
            *shared.write().unwrap_or_else(|e| e.into_inner()) = p;
            report.best_epoch = Some(epoch);
        }
        report
    });
    *params = shared.into_inner().unwrap_or_else(|e| e.into_inner());
    report
}
