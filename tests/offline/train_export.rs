//! The exported ONNX model computes what the trainer computes: after a short training run, tract's output
//! on raw windows (including `rc = +inf`, which the graph clamps) matches the trainer's own forward pass
//! within 1e-5.

use iart_infer::load_policy;

use iart_data::recording::{Recording, Row};
use iart_model::{write_onnx, Backend};
use iart_train::{predict, train, Dataset, Normalizer, TrainConfig};

fn dataset() -> Dataset {
    let rows: Vec<Row> = (0..300)
        .map(|k| {
            let e = 6.0 * ((k as f32) * 0.11).sin().abs();
            Row {
                seq: k,
                t: k as f64 / 30.0,
                features: [
                    e,
                    -e,
                    0.3 * e,
                    e,
                    if k % 4 == 0 {
                        f32::INFINITY
                    } else {
                        30.0 + (k % 50) as f32
                    },
                    15.0,
                    (k % 60 < 50) as u8 as f32,
                ],
                pos: [0.0; 3],
                label: if e > 4.0 { 2 } else { 1 },
                p_assist: f32::NAN,
                assist: 0,
                source: 2,
            }
        })
        .collect();
    let mut ds = Dataset::new(6);
    ds.push_recording(
        &Recording {
            path: "export.csv".into(),
            rows,
            torn_tail: false,
        },
        1.0,
    )
    .unwrap();
    ds
}

#[test]
fn tract_output_matches_the_trainer_forward_within_1e_5() {
    let ds = dataset();
    let cfg = TrainConfig {
        epochs: 5,
        batch: 16,
        hidden: 12,
        lr: 1e-2,
        threads: 2,
        seed: 3,
        ..TrainConfig::default()
    };
    let out = train(&ds, &cfg).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.onnx");
    write_onnx(&path, &out.weights, &out.meta).unwrap();
    let policy = load_policy(&path, Backend::Tract).unwrap();

    // Raw windows from the data plus hand-made ones with rc = +inf everywhere and huge finite rc.
    let mut raw: Vec<f32> = (0..40).flat_map(|k| ds.window_at(k * 7).to_vec()).collect();
    let mut inf = ds.window_at(3).to_vec();
    let mut huge = inf.clone();
    for t in 0..6 {
        inf[t * 7 + 4] = f32::INFINITY;
        huge[t * 7 + 4] = 1e30;
    }
    raw.extend_from_slice(&inf);
    raw.extend_from_slice(&huge);
    assert!(raw.iter().any(|v| v.is_infinite()));

    let norm = Normalizer::from_meta(&out.meta);
    let ours = predict(&out.weights, &norm, 6, &raw).unwrap();
    let theirs = policy.predict(&raw).unwrap();
    assert_eq!(ours.len(), 42);
    let worst = ours
        .iter()
        .zip(&theirs)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "max |trainer − tract| = {worst:e}");
    // rc = +inf and rc = 1e30 both clamp to rc_max, so they give the same output.
    assert_eq!(ours[40], ours[41]);
    assert!((theirs[40] - theirs[41]).abs() < 1e-6);
    // The outputs are not constant (the comparison is not vacuous).
    let spread = ours.iter().cloned().fold(f32::NEG_INFINITY, f32::max)
        - ours.iter().cloned().fold(f32::INFINITY, f32::min);
    assert!(spread > 0.05, "outputs barely vary: {spread}");
}
