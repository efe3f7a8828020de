//! Two training benchmarks. `train_epoch_3600x30_h100_b32`: seconds per training epoch of the paper's
//! configuration (3,600 windows × 30 × 7, batch 32, H = 100, Adam, weighted MSE) with 1 worker thread and
//! with 2 (the baseline is the 1-thread run in the same process; their ratio is the parallel speed-up).
//! One criterion iteration = one full epoch from the same starting weights. `train_step_b32_t30_i7`: one
//! training step (load, forward, backward, Adam) of a 32-window batch at H = 100 and H = 16 on every
//! packed GEMM kernel this CPU supports and on the `matrixmultiply` reference path, in the same run, so
//! their ratios can be read directly. For the PyTorch comparison run `scripts/compare_train.sh`.
//!
//! `cargo bench -p iart-train --bench train` (`-- train_step` for the kernel comparison alone)

use criterion::{criterion_group, criterion_main, BatchSize, BenchmarkId, Criterion};
use rand::SeedableRng;

use iart_core::kernels::Kernel;
use iart_train::fit::{fit, single_threaded_gemm, FitData, FitSettings};
use iart_train::lstm::{backward, forward, init_params, Adam, Dims, Workspace};
use iart_train::{Dataset, Normalizer};

const WINDOWS: usize = 3600;
const WINDOW: usize = 30;
const HIDDEN: usize = 100;
const BATCH: usize = 32;

fn bench(c: &mut Criterion) {
    single_threaded_gemm();
    let ds = Dataset::synthetic(WINDOWS, WINDOW, 1);
    let x = Normalizer::fit(&ds).apply(&ds.windows);
    let train: Vec<usize> = (0..ds.len()).collect();
    let data = FitData {
        x: &x,
        targets: &ds.targets,
        weights: &ds.weights,
        train: &train,
        val: &[],
        rotate_seed: None,
        steps: None,
    };
    let dims = Dims {
        hidden: HIDDEN,
        input: 7,
        steps: WINDOW,
    };
    let start = init_params(dims, &mut rand_pcg::Pcg64::seed_from_u64(1));

    let mut group = c.benchmark_group("train_epoch_3600x30_h100_b32");
    group.sample_size(10);
    for threads in [1usize, 2] {
        let settings = FitSettings {
            dims,
            epochs: 1,
            batch: BATCH,
            lr: 1e-3,
            threads,
            patience: None,
        };
        group.bench_with_input(BenchmarkId::new("threads", threads), &threads, |b, _| {
            let mut rng = rand_pcg::Pcg64::seed_from_u64(2);
            b.iter(|| {
                let mut p = start.clone();
                let r = fit(&mut p, &data, &settings, &mut rng, &mut |_| {});
                std::hint::black_box(r.losses[0])
            });
        });
    }
    group.finish();
}

/// One training step per iteration, cycling through 10 batches, on each path (`None`: matrixmultiply).
fn bench_kernels(c: &mut Criterion) {
    single_threaded_gemm();
    let ds = Dataset::synthetic(10 * BATCH, WINDOW, 1);
    let x = Normalizer::fit(&ds).apply(&ds.windows);
    let batches: Vec<Vec<usize>> = (0..10)
        .map(|b| (b * BATCH..(b + 1) * BATCH).collect())
        .collect();
    let paths: Vec<Option<Kernel>> = Kernel::available().map(Some).chain([None]).collect();
    let mut group = c.benchmark_group("train_step_b32_t30_i7");
    for hidden in [HIDDEN, 16] {
        let dims = Dims {
            hidden,
            input: 7,
            steps: WINDOW,
        };
        let start = init_params(dims, &mut rand_pcg::Pcg64::seed_from_u64(1));
        for &path in &paths {
            let name = path.map_or("matrixmultiply", Kernel::name);
            let id = BenchmarkId::new(name, format!("h{hidden}"));
            group.bench_function(id, |b| {
                let mut ws = Workspace::with_kernel(dims, BATCH, path);
                let mut grad = vec![0.0; dims.n_params()];
                let mut step = 0usize;
                // Every timed step starts from the same parameters and a fresh Adam (set up untimed), so
                // the paths see the same values however many iterations each runs.
                b.iter_batched_ref(
                    || (start.clone(), Adam::new(dims.n_params(), 1e-3)),
                    |(params, adam)| {
                        let idx = &batches[step % batches.len()];
                        let lo = idx[0];
                        step += 1;
                        let (y, w) = (&ds.targets[lo..lo + BATCH], &ds.weights[lo..lo + BATCH]);
                        let inv = 1.0 / w.iter().sum::<f32>();
                        ws.load(&x, idx);
                        forward(params, &mut ws, BATCH);
                        let loss = backward(params, &mut ws, BATCH, y, w, inv, None, &mut grad);
                        adam.step(params, &grad);
                        loss
                    },
                    BatchSize::SmallInput,
                );
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench, bench_kernels);
criterion_main!(benches);
