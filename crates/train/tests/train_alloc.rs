//! The training hot path allocates nothing on the kernel chosen for this CPU: a counting global
//! allocator shows that one forward + backward + Adam step on a preallocated workspace makes zero
//! allocations, and that a data-parallel `fit` makes the same number of allocations for 1 epoch as for 4
//! (all of them set-up, none per step). `train_alloc_portable` pins the same for the portable kernel. One
//! check per binary, run without libtest (`harness = false`), so no other thread allocates concurrently.

mod alloc_util;

use iart_core::kernels::kernel;
use iart_train::lstm::{Dims, Workspace};

#[global_allocator]
static A: alloc_util::Counting = alloc_util::Counting;

fn main() {
    training_steps_allocate_nothing();
    println!("train_alloc: training_steps_allocate_nothing ... ok");
}

fn training_steps_allocate_nothing() {
    // Every CPU gets a packed kernel (matrixmultiply, which allocates per call, is only the reference).
    let dims = Dims {
        hidden: 4,
        input: 7,
        steps: 2,
    };
    assert_eq!(Workspace::new(dims, 2).kernel(), Some(kernel()));
    alloc_util::assert_training_allocates_nothing(kernel(), "this CPU's kernel");
}
