//! The servo's hot path never allocates: a counting global allocator (this file is its own test binary,
//! so the allocator is isolated) counts, per thread, the allocations made while armed, and
//! many steps of `Servo::step` — with the closest-point tracker, every command combination, ramps,
//! clamps and the watchdog latch — plus the sim device and the seqlock handoff must count zero.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use iart_bridge::control::{Command, Measurement, Reference, Servo, ServoConfig};
use iart_bridge::device::sim::{SimConfig, SimDevice};
use iart_bridge::device::HapticDevice;
use iart_bridge::handoff::{seqlock, Words};
use iart_bridge::timing::TimingStats;
use iart_core::control::Phase;
use iart_core::V3;

struct Counting;

thread_local! {
    /// Whether this thread is being counted.
    static ARMED: Cell<bool> = const { Cell::new(false) };
    /// This thread's count (per thread, so tests running in parallel do not see each other's).
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note() {
    let _ = ARMED.try_with(|a| {
        if a.get() {
            let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        }
    });
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note();
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations (and frees) made on this thread while running `f`.
fn count<R>(f: impl FnOnce() -> R) -> (u64, R) {
    let before = ALLOCATIONS.with(|n| n.get());
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    (ALLOCATIONS.with(|n| n.get()) - before, r)
}

#[test]
fn the_counter_sees_an_allocation() {
    // Guard against a counter that counts nothing.
    let (n, v) = count(|| vec![1u8; 32]);
    assert!(n >= 1, "counting allocator is not counting");
    drop(v);
}

#[test]
fn servo_step_with_tracker_never_allocates() {
    let curve = iart_core::curves::build("figure8", &[] as &[(&str, f64)]).unwrap();
    let mut servo = Servo::new(ServoConfig::default()).unwrap();
    servo.set_reference(Some(Box::new(Reference::from_curve(curve.clone(), 0.0))));
    let pts = curve.points().len();
    let (n, sum) = count(|| {
        let mut sum = 0.0;
        for k in 0..50_000u32 {
            // Walk along the curve with an offset that grows and shrinks, through every command mix.
            let p = curve.points()[(k as usize / 10) % pts];
            let off = 20.0 * ((k as f64) * 0.002).sin();
            let meas = Measurement {
                pos: V3::new(p[0] + off, p[1] - 0.5 * off, p[2] + 3.0),
                vel: V3::new(100.0 * (k as f64 * 0.01).cos(), 0.0, -20.0),
            };
            let cmd = Command {
                on: (k / 700) % 3 != 0,
                phase: if (k / 1900) % 2 == 0 {
                    Phase::Tracking
                } else {
                    Phase::Returning
                },
                assist_seq: k / 5000,
                stale: (k % 5000) > 4700,
            };
            let f = servo.step(&meas, &cmd, 0.001);
            sum += f[0] + f[1] + f[2] + servo.features()[3];
        }
        sum
    });
    assert!(sum.is_finite());
    assert_eq!(n, 0, "Servo::step allocated {n} times in 50 000 steps");
    // A no-error zone takes the other target branch.
    servo.set_reference(Some(Box::new(Reference::from_curve(curve.clone(), 4.0))));
    let (n, _) = count(|| {
        for k in 0..5_000u32 {
            let meas = Measurement {
                pos: V3::new(k as f64 * 0.01, 5.0, 1.0),
                vel: V3::repeat(1.0),
            };
            let cmd = Command {
                on: true,
                phase: Phase::Tracking,
                assist_seq: 1,
                stale: false,
            };
            servo.step(&meas, &cmd, 0.001);
        }
    });
    assert_eq!(n, 0);
}

#[test]
fn sim_device_and_handoff_never_allocate() {
    let mut dev = SimDevice::new(SimConfig::preset(5, "circle", 3).unwrap());
    #[derive(Clone, Copy)]
    struct S([f64; 4]);
    impl Words<4> for S {
        fn to_words(&self) -> [u64; 4] {
            self.0.map(f64::to_bits)
        }
        fn from_words(w: [u64; 4]) -> Self {
            S(w.map(f64::from_bits))
        }
    }
    let (mut w, r) = seqlock(S([0.0; 4]));
    let mut timing = TimingStats::new(std::time::Duration::from_millis(1));
    let (n, last) = count(|| {
        let mut last = 0.0;
        for k in 0..20_000 {
            let now = std::time::Instant::now();
            timing.tick(now);
            let s = dev.read().unwrap();
            dev.command(V3::new(0.1, -0.2, (k % 7) as f64 * 0.05))
                .unwrap();
            w.write(&S([s.pos[0], s.pos[1], s.pos[2], k as f64]));
            last = r.try_read(4).map(|v| v.0[3]).unwrap_or(last);
            timing.work_done(now);
        }
        last
    });
    assert_eq!(last, 19_999.0);
    assert_eq!(n, 0, "sim device / seqlock / timing allocated {n} times");
}
