//! Property tests of the pure servo law: for any positions, velocities (including NaN and infinities),
//! commands, time steps and valid configurations, the force never exceeds the clamp, never changes by
//! more than the rate limit allows in a step, the gain never moves faster than the ramp, and once
//! assistance is off (or stale, or latched) the force reaches exactly zero within the ramp bound.

use iart_bridge::control::{Command, Measurement, Reference, Servo, ServoConfig};
use iart_core::control::Phase;
use iart_core::V3;
use proptest::prelude::*;

fn coord() -> impl Strategy<Value = f64> {
    prop_oneof![
        20 => -300.0..300.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(-1e12),
    ]
}

fn v3() -> impl Strategy<Value = V3> {
    [coord(), coord(), coord()].prop_map(V3::from)
}

fn dt() -> impl Strategy<Value = f64> {
    prop_oneof![
        20 => 0.0005..0.0015f64,
        2 => 0.0..0.05f64,
        1 => Just(-0.001),
        1 => Just(f64::NAN),
    ]
}

fn command() -> impl Strategy<Value = Command> {
    (
        any::<bool>(),
        any::<bool>(),
        0u32..3,
        prop::bool::weighted(0.1),
    )
        .prop_map(|(on, tracking, assist_seq, stale)| Command {
            on,
            phase: Phase::from_tracking(tracking),
            assist_seq,
            stale,
        })
}

fn config() -> impl Strategy<Value = ServoConfig> {
    (
        0.0..1.0f64,
        0.0..0.05f64,
        0.05..5.0f64,
        prop_oneof![Just(0.0), 0.001..0.5f64],
        0.5..200.0f64,
    )
        .prop_map(|(kp, kd, max_force_n, ramp_s, rate)| ServoConfig {
            kp,
            kd,
            max_force_n,
            ramp_s,
            rate_limit_n_per_s: rate,
            ..ServoConfig::default()
        })
}

fn servo(cfg: ServoConfig, radius: f64) -> Servo {
    let mut s = Servo::new(cfg).unwrap();
    let curve = iart_core::curves::build("circle", &[] as &[(&str, f64)]).unwrap();
    s.set_reference(Some(Box::new(Reference::from_curve(curve, radius))));
    s
}

fn effective_dt(cfg: &ServoConfig, dt: f64) -> f64 {
    if dt.is_finite() && dt > 0.0 {
        dt.min(cfg.max_dt_s)
    } else {
        0.0
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn force_stays_clamped_rate_limited_and_ramped(
        cfg in config(),
        radius in prop_oneof![Just(0.0), 0.0..10.0f64],
        steps in prop::collection::vec((v3(), v3(), command(), dt()), 1..300),
    ) {
        let mut s = servo(cfg, radius);
        let clamp = cfg.clamp_n();
        let mut prev = s.force();
        let mut prev_gain = s.gain();
        for (pos, vel, cmd, dt) in steps {
            let f = s.step(&Measurement { pos, vel }, &cmd, dt);
            let d = effective_dt(&cfg, dt);
            prop_assert!(f.iter().all(|x| x.is_finite()), "non-finite force {f:?}");
            prop_assert!(f.norm() <= clamp * (1.0 + 1e-12), "|F| = {} > clamp {clamp}", f.norm());
            let df = (f - prev).norm();
            prop_assert!(
                df <= cfg.rate_limit_n_per_s * d * (1.0 + 1e-9) + 1e-12,
                "|dF| = {df} > {} * {d}", cfg.rate_limit_n_per_s
            );
            let dg = (s.gain() - prev_gain).abs();
            let max_dg = if cfg.ramp_s > 0.0 { d / cfg.ramp_s } else { 1.0 };
            prop_assert!(dg <= max_dg + 1e-12, "gain moved {dg} > {max_dg}");
            prop_assert!((0.0..=1.0).contains(&s.gain()));
            prev = f;
            prev_gain = s.gain();
        }
    }

    #[test]
    fn force_is_exactly_zero_after_the_ramp_once_off(
        cfg in config(),
        warmup in prop::collection::vec((v3(), v3(), command(), dt()), 0..200),
        pos in [-100.0..100.0f64, -100.0..100.0f64, -100.0..100.0f64].prop_map(V3::from),
        vel in [-300.0..300.0f64, -300.0..300.0f64, -300.0..300.0f64].prop_map(V3::from),
        why_off in 0u8..3,
    ) {
        let mut s = servo(cfg, 0.0);
        for (p, v, c, d) in warmup {
            s.step(&Measurement { pos: p, vel: v }, &c, d);
        }
        // Assistance on and fresh for a while: some force builds up.
        let seq = 7;
        let on = Command { on: true, phase: Phase::Tracking, assist_seq: seq, stale: false };
        for _ in 0..300 {
            s.step(&Measurement { pos, vel }, &on, 0.001);
        }
        let off = match why_off {
            0 => Command { on: false, ..on },
            1 => Command { stale: true, ..on },
            // Stale once, then fresh again with the same ASSIST: latched.
            _ => {
                s.step(&Measurement { pos, vel }, &Command { stale: true, ..on }, 0.001);
                on
            }
        };
        let bound = cfg.ramp_s + cfg.clamp_n() / cfg.rate_limit_n_per_s;
        let n = (bound / 0.001).ceil() as usize + 2;
        for _ in 0..n {
            s.step(&Measurement { pos, vel }, &off, 0.001);
        }
        prop_assert_eq!(s.force(), V3::zeros());
        prop_assert!(!s.assist_active());
        prop_assert_eq!(s.gain(), 0.0);
    }

    #[test]
    fn a_new_assist_after_the_latch_brings_the_force_back(
        pos in [-100.0..100.0f64, -100.0..100.0f64, 5.0..100.0f64].prop_map(V3::from),
    ) {
        // The circle lies in a tilted plane through the origin; a point 5+ mm off it in z is off the
        // curve, so the ER force is non-zero.
        let cfg = ServoConfig::default();
        let mut s = servo(cfg, 0.0);
        let vel = V3::zeros();
        let on = |seq| Command { on: true, phase: Phase::Tracking, assist_seq: seq, stale: false };
        s.step(&Measurement { pos, vel }, &Command { stale: true, ..on(1) }, 0.001);
        for _ in 0..200 {
            s.step(&Measurement { pos, vel }, &on(1), 0.001);
        }
        prop_assert_eq!(s.force(), V3::zeros());
        for _ in 0..200 {
            s.step(&Measurement { pos, vel }, &on(2), 0.001);
        }
        prop_assert!(s.assist_active());
        prop_assert!(s.force().norm() > 0.0);
    }
}
