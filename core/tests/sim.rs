//! Simulated patient and world: determinism, stability across step sizes, the assistance force really
//! reducing error, and presets that differ.

use iart_core::control::ForceLimits;
use iart_core::curves::build;
use iart_core::features::global_state;
use iart_core::sim::{
    simulate, therapist_by_name, AssistMode, History, HistoryParams, Patient, SimError, SimSample,
    Subject, World, WorldConfig,
};
use iart_core::V3;

fn curve(name: &str) -> iart_core::Curve {
    build(name, &[] as &[(&str, f64)]).unwrap()
}

fn history() -> Box<dyn iart_core::sim::Therapist> {
    Box::new(History::new(HistoryParams::default(), false))
}

/// Mean error (mm) over tracking frames.
fn mean_tracking_error(samples: &[SimSample]) -> f64 {
    let tracking: Vec<f64> = samples
        .iter()
        .filter(|s| s.features[6] == 1.0)
        .map(|s| s.features[3] as f64)
        .collect();
    assert!(!tracking.is_empty());
    tracking.iter().sum::<f64>() / tracking.len() as f64
}

#[test]
fn world_is_deterministic_for_a_seed() {
    let cfg = WorldConfig {
        seed: 42,
        ..WorldConfig::default()
    };
    let subj = Subject::preset(5).unwrap();
    let a = simulate(curve("figure8"), subj.clone(), history(), cfg, 20.0).unwrap();
    let b = simulate(curve("figure8"), subj.clone(), history(), cfg, 20.0).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.len(), 600);
    let c = simulate(
        curve("figure8"),
        subj,
        history(),
        WorldConfig { seed: 43, ..cfg },
        20.0,
    )
    .unwrap();
    assert_ne!(a, c, "a different seed should give a different session");
}

#[test]
fn world_frames_have_increasing_seq_and_time_and_complete_trials() {
    let mut w = World::new(
        curve("circle"),
        Subject::preset(1).unwrap(),
        history(),
        WorldConfig::default(),
    )
    .unwrap();
    let s = w.run(40.0);
    for (k, x) in s.iter().enumerate() {
        assert_eq!(x.seq, k as u32);
        assert!((x.t - k as f64 / 30.0).abs() < 1e-9);
        assert!(x.features[..4].iter().all(|v| v.is_finite()));
        assert!(x.features[4] > 0.0);
    }
    let returning = s.iter().filter(|x| x.features[6] == 0.0).count();
    assert!(returning > 0, "never returned to the start");
    assert!(
        s.last().unwrap().trial >= 2,
        "circle trials should complete"
    );
    // e is the norm of the error vector in every frame.
    for x in &s {
        let ev = V3::new(
            x.features[0].into(),
            x.features[1].into(),
            x.features[2].into(),
        );
        assert!((ev.norm() - x.features[3] as f64).abs() < 1e-3);
    }
}

#[test]
fn assistance_reduces_error_of_a_drifting_patient() {
    let subj = Subject {
        drift_rate_hz: 0.4,
        drift_s: [2.0, 4.0],
        ..Subject::preset(7).unwrap()
    };
    let c = curve("helix");
    let cfg = WorldConfig {
        seed: 7,
        ..WorldConfig::default()
    };
    let run = |mode: AssistMode| {
        let mut w = World::new(c.clone(), subj.clone(), history(), cfg).unwrap();
        w.set_mode(mode);
        w.run(60.0)
    };
    let never = run(AssistMode::Never);
    let always = run(AssistMode::Always);
    let by_therapist = run(AssistMode::Therapist);
    let (e_never, e_always, e_ther) = (
        mean_tracking_error(&never),
        mean_tracking_error(&always),
        mean_tracking_error(&by_therapist),
    );
    assert!(
        e_always < 0.7 * e_never,
        "always {e_always:.2} vs never {e_never:.2}"
    );
    assert!(
        e_ther < e_never,
        "therapist {e_ther:.2} vs never {e_never:.2}"
    );
    assert!(never.iter().any(|s| s.drifting));
    assert!(never.iter().all(|s| !s.assist));
    assert!(
        never.iter().any(|s| s.label_on),
        "the shadow label is still recorded"
    );
    assert!(by_therapist.iter().any(|s| s.assist));
    assert!(by_therapist.iter().all(|s| s.assist == s.label_on));
}

#[test]
fn patient_stable_at_1ms_and_33ms_steps() {
    let c = curve("trefoil");
    let subj = Subject::preset(9).unwrap();
    let mut stats = Vec::new();
    for &dt in &[0.001, 1.0 / 30.0] {
        let mut p = Patient::new(subj.clone(), c.clone(), 3);
        let n = (30.0 / dt) as usize;
        let mut sum = 0.0;
        let mut count = 0usize;
        for _ in 0..n {
            let h = p.step(dt, V3::zeros());
            assert!(h.pos.iter().chain(&h.vel).all(|v| v.is_finite()));
            assert!(
                h.pos.iter().all(|v| v.abs() < 200.0),
                "left workspace: {:?}",
                h.pos
            );
            assert!(h.vel.norm() < 2000.0);
            if h.is_track {
                sum += global_state(&c, h.pos, h.vel, true).e;
                count += 1;
            }
        }
        stats.push((sum / count as f64, p.trial()));
    }
    let (e1, trials1) = stats[0];
    let (e2, trials2) = stats[1];
    assert!(
        (e1 - e2).abs() / e1 < 0.3,
        "mean error {e1} (1 ms) vs {e2} (33 ms)"
    );
    assert_eq!(trials1, trials2);
}

#[test]
fn patient_step_sizes_with_equal_substeps_agree_exactly() {
    // 33 x 1 ms and 1 x 33 ms both integrate with 1 ms substeps: identical trajectories.
    let c = curve("circle");
    let subj = Subject::preset(4).unwrap();
    let mut a = Patient::new(subj.clone(), c.clone(), 9);
    let mut b = Patient::new(subj, c, 9);
    for _ in 0..100 {
        for _ in 0..33 {
            a.step(0.001, V3::new(0.1, 0.0, 0.0));
        }
        b.step(0.033, V3::new(0.1, 0.0, 0.0));
    }
    let (ha, hb) = (a.sample(), b.sample());
    assert!(
        ha.pos.metric_distance(&hb.pos) < 1e-6,
        "{:?} vs {:?}",
        ha.pos,
        hb.pos
    );
}

#[test]
fn external_force_moves_the_hand() {
    let c = curve("line");
    let subj = Subject::preset(1).unwrap();
    let mut a = Patient::new(subj.clone(), c.clone(), 1);
    let mut b = Patient::new(subj, c, 1);
    for _ in 0..500 {
        a.step(0.001, V3::zeros());
        b.step(0.001, V3::new(0.0, 0.0, 0.5));
    }
    let dz = b.sample().pos[2] - a.sample().pos[2];
    // Static deflection 0.5 N * 1000 / (m w^2) is several mm for the presets.
    assert!(dz > 2.0, "dz = {dz}");
}

#[test]
fn an_action_tremor_calms_while_the_hand_rests_in_a_hesitation() {
    // A patient who hesitates often, with a large fast tremor.
    let base = Subject {
        noise_mm: 5.0,
        noise_tau_s: 0.05,
        hesitation_rate_hz: 0.5,
        drift_rate_hz: 0.0,
        ..Subject::preset(5).unwrap()
    };
    let speeds = |share: f64| {
        let subj = Subject {
            hesitation_noise_share: share,
            ..base.clone()
        };
        let mut p = Patient::new(subj, curve("circle"), 3);
        let (mut resting, mut moving) = (Vec::new(), Vec::new());
        for _ in 0..60_000 {
            let h = p.step(0.001, V3::zeros());
            if h.is_track {
                let v = h.vel.norm();
                if h.hesitating {
                    &mut resting
                } else {
                    &mut moving
                }
                .push(v);
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        (mean(&resting), mean(&moving))
    };
    let (rest_full, move_full) = speeds(1.0);
    let (rest_calm, move_calm) = speeds(0.25);
    assert!(rest_calm < 0.6 * rest_full, "{rest_calm} vs {rest_full}");
    // The tremor while moving is untouched (the same draws, away from the hesitations).
    assert!(
        (move_calm - move_full).abs() < 0.1 * move_full,
        "{move_calm} vs {move_full}"
    );
    // The default leaves the noise alone: a subject serialised before the field existed reads back
    // with it at 1.
    assert_eq!(Subject::preset(5).unwrap().hesitation_noise_share, 1.0);
}

#[test]
fn presets_differ_in_error_stats() {
    let c = curve("figure8");
    let cfg = WorldConfig {
        seed: 11,
        ..WorldConfig::default()
    };
    let mut means = Vec::new();
    for i in 1..=9 {
        let subj = Subject::preset(i).unwrap();
        let mut w = World::new(c.clone(), subj, history(), cfg).unwrap();
        w.set_mode(AssistMode::Never);
        means.push(mean_tracking_error(&w.run(40.0)));
    }
    for i in 0..9 {
        for j in (i + 1)..9 {
            assert!(
                (means[i] - means[j]).abs() > 1e-3,
                "subjects {} and {} have the same mean error",
                i + 1,
                j + 1
            );
        }
    }
    let mild = (means[0] + means[1] + means[2]) / 3.0;
    let severe = (means[6] + means[7] + means[8]) / 3.0;
    assert!(
        severe > 1.5 * mild,
        "mild {mild:.2} vs severe {severe:.2}: {means:?}"
    );
    assert!(Subject::preset(0).is_none());
    assert!(Subject::preset(10).is_none());
    assert_eq!(Subject::presets().len(), 9);
}

#[test]
fn world_rejects_bad_config() {
    let bad = |cfg: WorldConfig| {
        World::new(curve("line"), Subject::preset(1).unwrap(), history(), cfg).err()
    };
    assert!(matches!(
        bad(WorldConfig {
            rate_hz: 0.0,
            ..WorldConfig::default()
        }),
        Some(SimError::BadRate {
            what: "rate_hz",
            ..
        })
    ));
    assert!(matches!(
        bad(WorldConfig {
            servo_hz: 10.0,
            ..WorldConfig::default()
        }),
        Some(SimError::BadRate {
            what: "servo_hz",
            ..
        })
    ));
    let mut cfg = WorldConfig::default();
    cfg.er.kp = -1.0;
    assert!(matches!(bad(cfg), Some(SimError::BadGains(_))));
    let cfg = WorldConfig {
        limits: Some(ForceLimits {
            clamp_n: f64::NAN,
            ..ForceLimits::default()
        }),
        ..WorldConfig::default()
    };
    assert!(matches!(bad(cfg), Some(SimError::BadGains(_))));
}

#[test]
fn bridge_limits_cap_the_simulated_force_that_the_ideal_law_exceeds() {
    let run = |limits: Option<ForceLimits>| {
        let cfg = WorldConfig {
            seed: 5,
            limits,
            ..WorldConfig::default()
        };
        let mut w = World::new(curve("line"), Subject::preset(5).unwrap(), history(), cfg).unwrap();
        w.set_mode(AssistMode::Always);
        let samples = w.run(30.0);
        (w.max_force_n(), mean_tracking_error(&samples))
    };
    let (ideal, _) = run(None);
    let lim = ForceLimits::default();
    let (capped, e_capped) = run(Some(lim));
    // Returns start 130 mm from the start point: Kp = 0.1 N/mm asks for ~13 N there.
    assert!(ideal > 2.0 * lim.clamp_n, "ideal peak {ideal} N");
    assert!(capped <= lim.clamp_n + 1e-9, "capped peak {capped} N");
    assert!(
        capped > 0.8 * lim.clamp_n,
        "the capped force still pulls: {capped} N"
    );
    // Still assistance: the error is below what the patient makes alone.
    let mut w = World::new(
        curve("line"),
        Subject::preset(5).unwrap(),
        history(),
        WorldConfig {
            seed: 5,
            ..WorldConfig::default()
        },
    )
    .unwrap();
    w.set_mode(AssistMode::Never);
    let e_alone = mean_tracking_error(&w.run(30.0));
    assert!(e_capped < e_alone, "capped {e_capped} vs alone {e_alone}");
}

#[test]
fn therapist_names_build_and_run_in_a_world() {
    for name in iart_core::sim::THERAPIST_NAMES {
        let th = therapist_by_name(name, true).unwrap();
        let s = simulate(
            curve("square"),
            Subject::preset(6).unwrap(),
            th,
            WorldConfig::default(),
            10.0,
        )
        .unwrap();
        assert_eq!(s.len(), 300);
    }
}
