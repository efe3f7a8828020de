//! The t-tests against values worked out by hand (closed forms of Student's t for 2 degrees of freedom:
//! two-sided p = 1 − |t|/√(2 + t²)).

use iart::report::stats::{mean_var, paired_t, welch_t, BoxStats};
use iart_core::stats::quantile_linear;

#[test]
fn paired_t_matches_the_hand_computation() {
    // d = a − b = [1, 2, 6]: mean 3, variance ((−2)² + (−1)² + 3²)/2 = 7, t = 3/√(7/3), df 2.
    let a = [11.0, 12.0, 16.0];
    let b = [10.0, 10.0, 10.0];
    let r = paired_t(&a, &b).unwrap();
    assert!((r.t - 3.0 / (7.0f64 / 3.0).sqrt()).abs() < 1e-12, "{}", r.t);
    assert_eq!(r.df, 2.0);
    // t² = 27/7, so p = 1 − √(27/41).
    assert!(
        (r.p - (1.0 - (27.0f64 / 41.0).sqrt())).abs() < 1e-9,
        "{}",
        r.p
    );
    let swapped = paired_t(&b, &a).unwrap();
    assert!((swapped.t + r.t).abs() < 1e-12 && (swapped.p - r.p).abs() < 1e-12);
    assert!(paired_t(&[1.0], &[2.0]).is_none());
    assert!(paired_t(&[1.0, 2.0], &[2.0]).is_none());
    let constant = paired_t(&[2.0, 3.0], &[1.0, 2.0]).unwrap();
    assert!(constant.t.is_infinite() && constant.p == 0.0);
}

#[test]
fn welch_matches_the_hand_computation() {
    // x = [0, 2] (mean 1, s² 2), y = [3, 5] (mean 4, s² 2): t = −3/√2, df = (1 + 1)²/(1 + 1) = 2.
    let r = welch_t(&[0.0, 2.0], &[3.0, 5.0]).unwrap();
    assert!((r.t + 3.0 / 2f64.sqrt()).abs() < 1e-12);
    assert!((r.df - 2.0).abs() < 1e-12);
    assert!(
        (r.p - (1.0 - (9.0f64 / 13.0).sqrt())).abs() < 1e-9,
        "{}",
        r.p
    );
    // Unequal variances: x = [1, 2, 3] (s² 1), y = [3, 5, 7] (s² 4): t = −3/√(5/3), df = 50/17.
    let r = welch_t(&[1.0, 2.0, 3.0], &[3.0, 5.0, 7.0]).unwrap();
    assert!((r.t + 3.0 / (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
    assert!((r.df - 50.0 / 17.0).abs() < 1e-12, "{}", r.df);
    assert!(r.p > 0.05 && r.p < 0.15, "{}", r.p);
    assert!(welch_t(&[1.0], &[1.0, 2.0]).is_none());
}

#[test]
fn the_papers_realtime_test_reproduces() {
    // t(6) = 0.92 gives p = 0.39 in the paper. Build 7 differences with that t: mean m, sd s, t = m√7/s.
    let d = [1.0, -1.0, 2.0, -2.0, 0.5, -0.5, 0.0];
    let (_, v) = mean_var(&d);
    let shift = 0.92 * v.sqrt() / 7f64.sqrt();
    let a: Vec<f64> = d.iter().map(|x| x + shift + 10.0).collect();
    let b = vec![10.0; 7];
    let r = paired_t(&a, &b).unwrap();
    assert!((r.t - 0.92).abs() < 1e-9 && r.df == 6.0);
    assert!((r.p - 0.39).abs() < 0.005, "{}", r.p);
}

#[test]
fn box_stats_quartiles() {
    let s = [1.0, 2.0, 3.0, 4.0, 5.0, 100.0];
    assert_eq!(quantile_linear(&s, 0.5), 3.5);
    let b = BoxStats::of(&s).unwrap();
    assert_eq!((b.q1, b.median, b.q3), (2.25, 3.5, 4.75));
    assert_eq!(b.hi, 5.0, "100 is an outlier beyond 1.5 IQR");
    assert_eq!(b.lo, 1.0);
    assert!(BoxStats::of(&[f64::NAN]).is_none());
}
