//! Shared by the training allocation tests (`train_alloc`, `train_alloc_portable`): a counting global
//! allocator each binary installs, and the check that a training step on a given workspace, and a whole
//! data-parallel `fit`, allocate nothing per step.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use rand::SeedableRng;

use iart_core::kernels::Kernel;
use iart_train::fit::{fit, single_threaded_gemm, FitData, FitSettings};
use iart_train::lstm::{backward, forward, init_params, Adam, Dims, Workspace};
use iart_train::{Dataset, Normalizer};

/// Counts every allocation and reallocation; install with `#[global_allocator]`.
pub struct Counting;

/// Allocations so far.
pub static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

/// Five forward + backward + Adam steps on a workspace of `kernel` allocate nothing, and `fit` (whose
/// workspaces use the process's kernel) allocates as much for 1 epoch as for 4. `what` names the case.
pub fn assert_training_allocates_nothing(kernel: Kernel, what: &str) {
    single_threaded_gemm();
    let dims = Dims {
        hidden: 16,
        input: 7,
        steps: 8,
    };
    let ds = Dataset::synthetic(100, 8, 1);
    let x = Normalizer::fit(&ds).apply(&ds.windows);
    let mut params = init_params(dims, &mut rand_pcg::Pcg64::seed_from_u64(1));
    let mut ws = Workspace::with_kernel(dims, 16, Some(kernel));
    assert_eq!(ws.kernel(), Some(kernel));
    eprintln!("kernel: {kernel}");
    let mut grad = vec![0.0; dims.n_params()];
    let mut adam = Adam::new(dims.n_params(), 1e-3);
    let idx: Vec<usize> = (0..16).collect();
    let (y, w) = (ds.targets[..16].to_vec(), ds.weights[..16].to_vec());
    // Warm up once (one-time initialisation such as CPU feature detection is not a per-step cost).
    ws.load(&x, &idx);
    forward(&params, &mut ws, 16);
    backward(&params, &mut ws, 16, &y, &w, 1.0 / 16.0, None, &mut grad);

    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..5 {
        ws.load(&x, &idx);
        forward(&params, &mut ws, 16);
        backward(&params, &mut ws, 16, &y, &w, 1.0 / 16.0, None, &mut grad);
        adam.step(&mut params, &grad);
    }
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst) - before,
        0,
        "a training step on {what} allocated"
    );

    let train: Vec<usize> = (0..100).collect();
    let data = FitData {
        x: &x,
        targets: &ds.targets,
        weights: &ds.weights,
        train: &train,
        val: &[],
        // With the rotation augmentation on: its per-window rotation (nalgebra's stack matrices) must not
        // allocate either.
        rotate_seed: Some(7),
        steps: None,
    };
    let count = |epochs: usize| {
        let s = FitSettings {
            dims,
            epochs,
            batch: 10,
            lr: 1e-3,
            threads: 2,
            patience: None,
        };
        let mut p = params.clone();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let before = ALLOCS.load(Ordering::SeqCst);
        let r = fit(&mut p, &data, &s, &mut rng, &mut |_| {});
        let n = ALLOCS.load(Ordering::SeqCst) - before;
        assert_eq!(r.epochs_run, epochs);
        n
    };
    let one = count(1);
    let four = count(4);
    assert_eq!(
        one, four,
        "allocations grew with the number of steps on {what} (1 epoch: {one}, 4 epochs: {four})"
    );
}
