//! The portable packed kernel allocates nothing either (the CPU-specific ones are pinned by
//! `train_alloc`): a training step on a workspace made explicitly for [`Kernel::Portable`] makes zero
//! allocations, and with `IART_KERNEL=portable` set before anything picks a kernel, so that `fit`'s own
//! workspaces use it too, a data-parallel `fit` makes as many allocations for 1 epoch as for 4. One test
//! per binary, so no other test allocates concurrently or picks the kernel first.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use rand::SeedableRng;

use iart::train::fit::{fit, single_threaded_gemm, FitData, FitSettings};
use iart::train::kernels::{kernel, Kernel};
use iart::train::lstm::{backward, forward, init_params, Adam, Dims, Workspace};
use iart::train::{Dataset, Normalizer};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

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

#[global_allocator]
static A: Counting = Counting;

#[test]
fn training_steps_on_the_portable_kernel_allocate_nothing() {
    // Edition 2021: safe; this is the binary's only test and nothing has chosen a kernel yet.
    std::env::set_var("IART_KERNEL", "portable");
    assert_eq!(kernel(), Kernel::Portable);
    single_threaded_gemm();
    let dims = Dims {
        hidden: 16,
        input: 7,
        steps: 8,
    };
    let ds = Dataset::synthetic(100, 8, 1);
    let x = Normalizer::fit(&ds).apply(&ds.windows);
    let mut params = init_params(dims, &mut rand_pcg::Pcg64::seed_from_u64(1));
    let mut ws = Workspace::with_kernel(dims, 16, Some(Kernel::Portable));
    let mut grad = vec![0.0; dims.n_params()];
    let mut adam = Adam::new(dims.n_params(), 1e-3);
    let idx: Vec<usize> = (0..16).collect();
    let (y, w) = (ds.targets[..16].to_vec(), ds.weights[..16].to_vec());
    ws.load(&x, &idx);
    forward(&params, &mut ws, 16);
    backward(&params, &mut ws, 16, &y, &w, 1.0 / 16.0, &mut grad);

    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..5 {
        ws.load(&x, &idx);
        forward(&params, &mut ws, 16);
        backward(&params, &mut ws, 16, &y, &w, 1.0 / 16.0, &mut grad);
        adam.step(&mut params, &grad);
    }
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst) - before,
        0,
        "a training step on the portable kernel allocated"
    );

    let train: Vec<usize> = (0..100).collect();
    let data = FitData {
        x: &x,
        targets: &ds.targets,
        weights: &ds.weights,
        train: &train,
        val: &[],
        rotate_seed: None,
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
        "allocations grew with the number of steps on the portable kernel (1 epoch: {one}, 4 epochs: \
         {four})"
    );
}
