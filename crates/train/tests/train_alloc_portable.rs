//! The portable packed kernel allocates nothing either (the CPU-specific ones are pinned by
//! `train_alloc`): a training step on a workspace made explicitly for [`Kernel::Portable`] makes zero
//! allocations, and with `IART_KERNEL=portable` set before anything picks a kernel, so that `fit`'s own
//! workspaces use it too, a data-parallel `fit` makes as many allocations for 1 epoch as for 4. One check
//! per binary, run without libtest (`harness = false`), so no other thread allocates concurrently or
//! picks the kernel first.

mod alloc_util;

use iart_core::kernels::{kernel, Kernel};

#[global_allocator]
static A: alloc_util::Counting = alloc_util::Counting;

fn main() {
    training_steps_on_the_portable_kernel_allocate_nothing();
    println!("train_alloc_portable: training_steps_on_the_portable_kernel_allocate_nothing ... ok");
}

fn training_steps_on_the_portable_kernel_allocate_nothing() {
    // Edition 2021: safe; this is the binary's only check and nothing has chosen a kernel yet.
    std::env::set_var("IART_KERNEL", "portable");
    assert_eq!(kernel(), Kernel::Portable);
    alloc_util::assert_training_allocates_nothing(Kernel::Portable, "the portable kernel");
}
