//! Property tests for the geometry and the ER law.

use iart_core::control::{er_force, target_point, Phase};
use iart_core::curves::{build, Curve};
use iart_core::features::{closest_point, local_state, radius_of_curvature, Tracker};
use iart_core::V3;
use proptest::prelude::*;

fn coord() -> impl Strategy<Value = f64> {
    -100.0..100.0f64
}

fn point() -> impl Strategy<Value = V3> {
    [coord(), coord(), coord()].prop_map(V3::from)
}

fn polyline() -> impl Strategy<Value = Vec<V3>> {
    prop::collection::vec(point(), 2..8)
}

fn library_curve() -> impl Strategy<Value = Curve> {
    prop::sample::select(vec![
        "line", "circle", "helix", "figure8", "trefoil", "spiral", "sinusoid", "square", "zigzag",
    ])
    .prop_map(|n| build(n, &[("spacing", 2.0)]).unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn resampled_points_are_uniform_and_on_the_input(pts in polyline(), spacing in 0.5..10.0f64) {
        let total: f64 = pts.windows(2).map(|w| w[0].metric_distance(&w[1])).sum();
        prop_assume!(total > 1.0);
        let c = Curve::from_points(&pts, spacing).unwrap();
        prop_assert!(c.spacing() <= spacing + 1e-12);
        prop_assert!((c.length() - total).abs() < 1e-9 * total.max(1.0));
        prop_assert_eq!(c.start(), pts[0]);
        prop_assert!(c.end().metric_distance(&pts[pts.len() - 1]) < 1e-9);
        // Each resampled point lies on the input polyline.
        let raw_dist = |q: V3| {
            pts.windows(2)
                .map(|w| {
                    let ab = w[1] - w[0];
                    let l2 = ab.dot(&ab);
                    let u = if l2 > 0.0 { ((q - w[0]).dot(&ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
                    q.metric_distance(&w[0].lerp(&w[1], u))
                })
                .fold(f64::INFINITY, f64::min)
        };
        for q in c.points() {
            prop_assert!(raw_dist(*q) < 1e-8);
        }
    }

    #[test]
    fn e_is_norm_of_error_and_closest_point_is_on_the_curve(c in library_curve(), x in point(), v in point()) {
        let cl = closest_point(&c, x);
        let st = local_state(&c, &cl, x, v, true, 5.0);
        prop_assert!((st.e - st.error().norm()).abs() < 1e-12);
        prop_assert!((st.e - cl.distance).abs() < 1e-9);
        prop_assert!((st.v - v.norm()).abs() < 1e-12);
        // x_l is on the polyline: its own closest point is itself.
        prop_assert!(closest_point(&c, cl.point).distance < 1e-9);
        // ... at the reported arc length.
        prop_assert!(c.point_at(cl.s).metric_distance(&cl.point) < 1e-6);
        // No vertex is closer than the closest point.
        for p in c.points() {
            prop_assert!(p.metric_distance(&x) >= cl.distance - 1e-9);
        }
        prop_assert!(st.rc > 0.0);
    }

    #[test]
    fn tracker_is_never_closer_than_global(c in library_curve(), xs in prop::collection::vec(point(), 1..20)) {
        let mut tr = Tracker::new(c.clone());
        for x in xs {
            let t = tr.locate(x);
            let g = closest_point(&c, x);
            prop_assert!(t.distance >= g.distance - 1e-9);
            prop_assert!(closest_point(&c, t.point).distance < 1e-9);
            prop_assert!(t.s >= 0.0 && t.s <= c.length());
        }
    }

    #[test]
    fn rc_is_positive_or_infinite(c in library_curve(), s in 0.0..1.0f64) {
        let rc = radius_of_curvature(&c, s * c.length(), 5.0);
        prop_assert!(rc > 0.0);
        prop_assert!(!rc.is_nan());
    }

    #[test]
    fn csv_round_trip(pts in polyline()) {
        let total: f64 = pts.windows(2).map(|w| w[0].metric_distance(&w[1])).sum();
        prop_assume!(total > 1.0);
        let c = Curve::from_points(&pts, 1.0).unwrap();
        let back = iart_core::curves::parse_csv_points(&c.to_csv_string()).unwrap();
        prop_assert_eq!(back.as_slice(), c.points());
    }

    #[test]
    fn er_force_zero_inside_and_pd_outside(x in point(), xd in point(), v in point(), r in 0.0..20.0f64,
                                            kp in 0.0..0.5f64, kd in 0.0..0.01f64) {
        let d = x.metric_distance(&xd);
        let f = er_force(x, v, xd, d, r, kp, kd);
        if d > r {
            for i in 0..3 {
                prop_assert!((f[i] - (kp * (xd[i] - x[i]) - kd * v[i])).abs() < 1e-9);
            }
        } else {
            prop_assert_eq!(f, V3::zeros());
        }
    }

    #[test]
    fn tube_target_is_on_the_tube_surface(c in library_curve(), x in point(), r in 0.5..10.0f64) {
        let cl = closest_point(&c, x);
        let t = target_point(&c, &cl, x, Phase::Tracking, r);
        prop_assert!((t.d - cl.distance).abs() < 1e-9);
        if t.d > r {
            prop_assert!((t.x_d.metric_distance(&cl.point) - r).abs() < 1e-9);
            prop_assert!((t.x_d.metric_distance(&x) - (t.d - r)).abs() < 1e-9);
        } else {
            prop_assert_eq!(t.x_d, x);
        }
    }
}
