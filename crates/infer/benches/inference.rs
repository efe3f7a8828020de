//! Inference cost per call for an H = 100, 30-sample model, in one run: the native engine on every kernel
//! this CPU has (`native-avx512`, `native-avx2`, `native-portable`), tract, ONNX Runtime (feature `ort`
//! with `ORT_DYLIB_PATH` set) and the plain-f64 reference forward, at batch 1, 30 and 64; then the shipped
//! default model (the 5 × 16 committee) on the same engines at the same batch sizes, and one session's
//! decision on it per new sample, recomputing the window against the native stream (`session_default_model`,
//! per kernel), and one decision per call round robin over 1, 100 and 1,000 sessions each on its own
//! random committee (`sessions_own_models`: a clinic's load, whose weights and lane states are cold by
//! the time a session comes round again). Criterion reports time per call and windows per second. Also times the batch sizes around the tract pad/single-window crossover
//! (`PAD_CROSSOVER`).
//!
//! `cargo bench -p iart-infer --bench inference [--features ort]`

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use iart_core::kernels::{self, Kernel};
use iart_infer::{load_policy, NativePolicy};
use iart_model::{
    random_committee_weights, random_meta, reference_forward, synthetic_meta, synthetic_windows,
    write_onnx, Backend, LstmWeights, Policy,
};

const HIDDEN: usize = 100;

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temp dir");
    let weights = LstmWeights::random(HIDDEN, 0.3, 5);
    let meta = synthetic_meta(HIDDEN, 5);
    let path = dir.path().join("bench_h100.onnx");
    write_onnx(&path, &weights, &meta).expect("write model");
    let windows = synthetic_windows(64, meta.window, 5);
    let wl = meta.window_len();

    let policies = engines(&path);
    let mut group = c.benchmark_group("inference_h100");
    for batch in [1usize, 30, 64] {
        let input = &windows[..batch * wl];
        group.throughput(Throughput::Elements(batch as u64));
        group.bench_with_input(BenchmarkId::new("reference", batch), &batch, |b, _| {
            b.iter(|| {
                input
                    .chunks_exact(wl)
                    .map(|w| reference_forward(&weights, &meta, black_box(w)))
                    .sum::<f32>()
            })
        });
        for (name, policy) in &policies {
            group.bench_with_input(BenchmarkId::new(name.as_str(), batch), &batch, |b, _| {
                b.iter(|| policy.predict(black_box(input)).expect("predict"))
            });
        }
    }
    group.finish();

    // The shipped default model (the 5 × 16 committee): one window is what a session with its own model
    // asks for.
    let shipped =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default.onnx");
    let shipped_engines = engines(&shipped);
    // Its own window length (60 samples since the two-second default), not the H = 100 model's.
    let shipped_meta = shipped_engines[0].1.meta().clone();
    let shipped_windows = synthetic_windows(64, shipped_meta.window, 5);
    let swl = shipped_meta.window_len();
    let mut group = c.benchmark_group("inference_default_model");
    for batch in [1usize, 30, 64] {
        let input = &shipped_windows[..batch * swl];
        group.throughput(Throughput::Elements(batch as u64));
        for (name, policy) in &shipped_engines {
            group.bench_with_input(BenchmarkId::new(name.as_str(), batch), &batch, |b, _| {
                b.iter(|| policy.predict(black_box(input)).expect("predict"))
            });
        }
    }
    group.finish();

    // One session on the shipped model, one decision per new sample: the window recomputed (what the
    // server does) against the stream that advances every window's state by the sample.
    let mut group = c.benchmark_group("session_default_model");
    group.throughput(Throughput::Elements(1));
    for kernel in Kernel::available() {
        let native = NativePolicy::from_bytes(
            &shipped,
            &std::fs::read(&shipped).expect("read the shipped model"),
            kernel,
        )
        .expect("shipped model");
        let window = &shipped_windows[..swl];
        group.bench_function(BenchmarkId::new("recompute", kernel.name()), |b| {
            b.iter(|| native.predict(black_box(window)).expect("predict"))
        });
        let mut stream = native.window_stream();
        let mut t = 0usize;
        group.bench_function(BenchmarkId::new("stream", kernel.name()), |b| {
            b.iter(|| {
                let k = t % (shipped_windows.len() / 7);
                t += 1;
                let sample: [f32; 7] = shipped_windows[k * 7..k * 7 + 7].try_into().expect("7");
                stream.push(black_box(&sample))
            })
        });
    }
    group.finish();

    // Many sessions, each on its own model (a clinic's load): one decision per call, round robin over
    // `n` streams on `n` distinct committees shaped like `iart harness make-models` writes, so the
    // weights and lane states of one session are cold by the time it is served again.
    let mut group = c.benchmark_group("sessions_own_models");
    group.throughput(Throughput::Elements(1));
    let samples = shipped_windows.len() / 7;
    for n in [1usize, 100, 1000] {
        // Built at the first call (criterion calls the routine once per sample), so that a filter
        // that skips the group does not pay for 1,000 models.
        let mut built = None;
        let mut t = 0usize;
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, &n| {
            let streams: &mut Vec<_> = built.get_or_insert_with(|| {
                (0..n as u64)
                    .map(|seed| {
                        let w = random_committee_weights(80, 5, seed);
                        let m = random_meta(80, 60, seed);
                        let k = kernels::kernel();
                        NativePolicy::from_parts(&shipped, format!("r{seed}"), &w, m, k)
                            .window_stream()
                    })
                    .collect()
            });
            b.iter(|| {
                let k = t % samples;
                let s = &mut streams[t % n];
                t += 1;
                let sample: [f32; 7] = shipped_windows[k * 7..k * 7 + 7].try_into().expect("7");
                s.push(black_box(&sample))
            })
        });
    }
    group.finish();

    // Where padding a remainder into one batch-64 run beats running it window by window.
    let tract = &policies
        .iter()
        .find(|(n, _)| n == "tract")
        .expect("tract")
        .1;
    let mut group = c.benchmark_group("tract_remainder_h100");
    for n in [8usize, 24, 32, 40] {
        let input = &windows[..n * wl];
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| tract.predict(black_box(input)).expect("predict"))
        });
    }
    group.finish();
}

/// Every engine that can run here for the model at `path`: native on each kernel, tract, and ort if built.
fn engines(path: &std::path::Path) -> Vec<(String, Arc<dyn Policy>)> {
    let bytes = std::fs::read(path).expect("read model");
    let mut out: Vec<(String, Arc<dyn Policy>)> = Kernel::available()
        .map(|k| {
            let p = NativePolicy::from_bytes(path, &bytes, k).expect("native load");
            (
                format!("native-{}", k.name()),
                Arc::new(p) as Arc<dyn Policy>,
            )
        })
        .collect();
    out.push((
        "tract".into(),
        load_policy(path, Backend::Tract).expect("tract load"),
    ));
    if cfg!(feature = "ort") && std::env::var_os("ORT_DYLIB_PATH").is_some() {
        out.push((
            "ort".into(),
            load_policy(path, Backend::Ort).expect("ort load"),
        ));
    } else {
        eprintln!("inference bench: ort skipped (needs --features ort and ORT_DYLIB_PATH)");
    }
    out
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = bench
}
criterion_main!(benches);
