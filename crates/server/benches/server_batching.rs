//! What the server's batching inference worker buys: 64 windows scored through `ModelHandle::infer`
//! one after another (each a batch of 1, the baseline) versus 64 concurrent requests that the worker
//! drains into one `predict` call, for an H = 100, 30-sample model of seeded random weights (untrained).
//! Read the two figures as a ratio; both include the channel and oneshot round trip.
//!
//! `cargo bench -p iart-server --bench server_batching`

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use futures::future::join_all;
use iart_infer::load_policy;
use iart_model::write_random_model;
use iart_model::{synthetic_windows, Backend};
use iart_server::models::{InferencePool, ModelHandle};

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("default.onnx");
    let (_, meta) = write_random_model(&path, 100, 30, 1).expect("write model");
    let policy = load_policy(&path, Backend::Tract).expect("load model");
    let pool = InferencePool::start(1, 64).expect("worker");
    let handle = ModelHandle::new(policy, "default.onnx".into(), pool);
    let windows = synthetic_windows(64, meta.window, 3);
    let wl = meta.window_len();
    let per: Vec<Vec<f32>> = windows.chunks_exact(wl).map(|w| w.to_vec()).collect();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");

    let mut g = c.benchmark_group("server_worker_64_windows");
    g.throughput(Throughput::Elements(64));
    g.bench_function("sequential_baseline", |b| {
        b.iter(|| {
            rt.block_on(async {
                for w in &per {
                    handle.infer(w.clone()).await.expect("infer");
                }
            })
        })
    });
    g.bench_function("concurrent_batched", |b| {
        b.iter(|| {
            rt.block_on(async {
                let all = join_all(per.iter().map(|w| handle.infer(w.clone()))).await;
                assert!(all.iter().all(|p| p.is_ok()));
            })
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
