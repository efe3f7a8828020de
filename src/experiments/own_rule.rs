//! The reference ceiling of the generalisation experiment: a learner that is told the therapist's family,
//! so knows the exact rule the simulated therapist follows, and fits only its parameters on the
//! demonstration. [`fit`] searches each parameter on a grid set by its unit (`_mm`, `_mm_s`, `_s`) by
//! coordinate ascent on the demonstration's accuracy, from several therapists drawn from the family (its
//! prior, deterministic in the seed), then refines the best on a finer grid. [`replay`] runs a drawn
//! therapist over a recording's rows, as it ran while recording, and [`replay_windowed`] restarts it on
//! each of a model's windows. It is a reference, not a bound (the search can stop at a
//! local optimum, and one demonstration can leave a parameter unidentified), but a learner without that
//! knowledge is not expected to beat it: the gap between it and the model says how much of a target is
//! the learner's.

use iart_core::features::LocalState;
use iart_core::sim::families::{DrawnTherapist, TherapistFamily};
use iart_data::dataset::target_of;
use iart_data::recording::Row;

/// Starts of the coarse search (therapists drawn from the family).
const STARTS: u64 = 12;
/// Passes of coordinate ascent per search (each stops early when nothing moves).
const PASSES: usize = 3;

/// The search range and the coarse and fine steps of a parameter, by the unit its name ends in.
fn grid(name: &str, fine: bool) -> Vec<f64> {
    let (lo, hi, coarse, fine_step): (f64, f64, f64, f64) = if name.ends_with("_mm_s") {
        (0.0, 40.0, 0.5, 0.1)
    } else if name.ends_with("_mm") {
        (0.5, 30.0, 0.5, 0.1)
    } else {
        (0.0, 1.5, 0.03, 0.01)
    };
    let step = if fine { fine_step } else { coarse };
    let n = ((hi - lo) / step).round() as usize;
    (0..=n)
        .map(|i| ((lo + i as f64 * step) * 1000.0).round() / 1000.0)
        .collect()
}

/// The decisions of a fresh `therapist` on `rows`, in order (it sees each row's features and time).
pub fn replay(therapist: &DrawnTherapist, rows: &[Row]) -> Vec<bool> {
    let mut th = therapist.build();
    rows.iter()
        .map(|r| th.decide(&LocalState::from_f32(r.features), r.t))
        .collect()
}

/// `therapist` restarted on every window: for each row from `window - 1` on, what a fresh therapist
/// decides at that row after seeing only the `window` rows that end there (the earlier rows get the
/// whole-recording decision of [`replay`]). It knows nothing of the state before the window, where a
/// model can guess it from what the window shows, so it is not a bound on a windowed model either.
pub fn replay_windowed(therapist: &DrawnTherapist, rows: &[Row], window: usize) -> Vec<bool> {
    let w = window.max(1);
    let mut decided = replay(therapist, rows);
    for end in w - 1..rows.len() {
        decided[end] = replay(therapist, &rows[end + 1 - w..=end])[w - 1];
    }
    decided
}

/// Share (0–1) of `rows[from..]` on which `therapist` agrees with the recorded targets (`targets[k]`,
/// [`target_of`] row `k`).
fn agreement(therapist: &DrawnTherapist, rows: &[Row], targets: &[bool], from: usize) -> f64 {
    let decided = replay(therapist, rows);
    let n = rows.len().saturating_sub(from);
    if n == 0 {
        return 0.0;
    }
    let same = targets[from..]
        .iter()
        .zip(&decided[from..])
        .filter(|(t, d)| t == d)
        .count();
    same as f64 / n as f64
}

/// Coordinate ascent from `start` on the grids (coarse or fine); returns the best agreement and where.
fn ascend(
    family: TherapistFamily,
    mut params: Vec<(String, f64)>,
    rows: &[Row],
    targets: &[bool],
    from: usize,
    fine: bool,
) -> (f64, Vec<(String, f64)>) {
    let score = |p: &[(String, f64)]| {
        agreement(
            &DrawnTherapist {
                family,
                params: p.to_vec(),
            },
            rows,
            targets,
            from,
        )
    };
    let mut best = score(&params);
    for _ in 0..PASSES {
        let mut moved = false;
        for j in 0..params.len() {
            for v in grid(&params[j].0, fine) {
                let old = params[j].1;
                params[j].1 = v;
                let s = score(&params);
                if s > best {
                    best = s;
                    moved = true;
                } else {
                    params[j].1 = old;
                }
            }
        }
        if !moved {
            break;
        }
    }
    (best, params)
}

/// A therapist of `family` whose parameters are fitted on `demo` (agreement with its targets from row
/// `from` on, the rows the model is scored on); deterministic in `seed`. Returns it and its agreement on
/// the demonstration (0–1).
pub fn fit(family: TherapistFamily, demo: &[Row], from: usize, seed: u64) -> (DrawnTherapist, f64) {
    let targets: Vec<bool> = demo.iter().map(target_of).collect();
    // Starts: therapists drawn from the family itself (its prior), each climbed on the coarse grid.
    let (_, params) = (0..STARTS)
        .map(|s| {
            let start = family
                .draw(super::generalise::case_seed(seed, 0, 1000 + s))
                .params;
            ascend(family, start, demo, &targets, from, false)
        })
        .fold((f64::NEG_INFINITY, Vec::new()), |a, b| {
            if b.0 > a.0 {
                b
            } else {
                a
            }
        });
    let (best, params) = ascend(family, params, demo, &targets, from, true);
    (DrawnTherapist { family, params }, best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use iart_core::sim::families::{CurveFamily, PatientFamily};
    use iart_core::sim::{World, WorldConfig};

    fn record(therapist: &DrawnTherapist, seconds: f64, seed: u64) -> Vec<Row> {
        let subject = PatientFamily::ALL[1].draw(1, seed);
        let cfg = WorldConfig {
            rate_hz: 30.0,
            seed,
            ..WorldConfig::default()
        };
        let (_, curve) = CurveFamily::ALL[2].draw(seed);
        let mut world = World::new(curve, subject, therapist.build(), cfg).unwrap();
        crate::sim_cli::rows_of(world.run(seconds))
    }

    #[test]
    fn replaying_the_recording_therapist_reproduces_every_recorded_decision() {
        for family in TherapistFamily::ALL {
            let th = family.draw(7);
            let rows = record(&th, 40.0, 3);
            let decided = replay(&th, &rows);
            let differ = rows
                .iter()
                .zip(&decided)
                .filter(|(r, &d)| target_of(r) != d)
                .count();
            assert_eq!(differ, 0, "{}: {differ} rows differ", family.name());
            assert!(
                decided.iter().any(|&d| d),
                "{} never assisted",
                family.name()
            );
        }
    }

    #[test]
    fn a_rule_limited_to_a_window_decides_as_with_the_whole_recording_only_when_its_waits_fit() {
        let th = TherapistFamily::OnStop.draw(7);
        let rows = record(&th, 40.0, 3);
        let whole = replay(&th, &rows);
        // Two seconds hold the stop and resume tests and their reaction delays (at most 0.9 s)...
        let two_s = replay_windowed(&th, &rows, 60);
        let same = whole.iter().zip(&two_s).filter(|(a, b)| a == b).count();
        assert!(
            same as f64 > 0.98 * rows.len() as f64,
            "{same} of {}",
            rows.len()
        );
        // ...one sample holds no history, and the rule never assists on a single sample.
        let one = replay_windowed(&th, &rows, 1);
        assert!(whole.iter().any(|&d| d));
        assert!(!one.iter().any(|&d| d));
    }

    #[test]
    fn a_fitted_on_stop_rule_agrees_with_its_demonstration_better_than_a_wrong_draw() {
        let family = TherapistFamily::OnStop;
        let truth = family.draw(11);
        let demo = record(&truth, 60.0, 5);
        let (fitted, acc) = fit(family, &demo, 29, 1);
        // Another therapist of the same family, its parameters drawn afresh, is the baseline to beat.
        let targets: Vec<bool> = demo.iter().map(target_of).collect();
        let other = agreement(&family.draw(12), &demo, &targets, 29);
        assert!(acc > 0.98, "fitted agreement {acc}");
        assert!(acc >= other, "fitted {acc} vs another draw {other}");
        assert_eq!(fitted.family, family);
        assert_eq!(
            fitted.params.iter().map(|p| &p.0).collect::<Vec<_>>(),
            truth.params.iter().map(|p| &p.0).collect::<Vec<_>>()
        );
    }
}
