//! `iart experiment dagger` end to end on a short run: the JSON keys the issue names, the registry it
//! leaves (v1 trained, v2 and v3 retrained from scratch as committees, v3 current), the recordings, the report and the box plot.

use iart::experiments::dagger::{run, DaggerOptions};

#[test]
fn dagger_experiment_writes_its_figures_registry_and_report() {
    let dir = tempfile::tempdir().unwrap();
    let a = DaggerOptions {
        seed: 2,
        json: true,
        out: dir.path().join("x"),
        subject: 5,
        curve: "line".into(),
        demo_seconds: 20.0,
        dagger_seconds: 12.0,
        test_seconds: 30.0,
        preset: iart_train::Preset::Generalise,
        epochs: Some(20),
        retrain_epochs: Some(3),
        warm_start: false,
        iterations: 2,
        beta: 20.0,
        override_on_mm: 12.0,
        override_off_mm: 6.0,
        override_delay_s: 0.3,
        no_override_hold: false,
        no_override_anticipate: false,
        no_override_remember: false,
        no_augment_rotation: false,
        ideal_force: false,
        hidden: Some(4),
        threads: Some(1),
        no_plots: false,
    };
    let r = run(&a, &mut |_| {}).unwrap();
    let v = serde_json::to_value(&r).unwrap();
    for k in ["returning_assist_pct_before", "returning_assist_pct_after"] {
        let x = v[k].as_f64().unwrap_or(f64::NAN);
        assert!((0.0..=100.0).contains(&x), "{k} = {x}");
    }
    for k in ["therapist_model", "therapist_modified", "model_modified"] {
        assert!(v["welch_p"].get(k).is_some(), "welch_p.{k} missing: {v}");
    }
    assert_eq!(v["policies"].as_array().unwrap().len(), 3);
    assert!(r.overrides > 0, "the patient overrode the model");
    let out = &a.out;
    assert_eq!(
        std::fs::read_to_string(out.join("models/sim-dagger/current")).unwrap(),
        format!("v{}.onnx\n", a.iterations + 1),
        "v1, then one version per DAgger iteration, the last promoted"
    );
    // Each retrain trains the preset's committee afresh on the demonstration and every override so far.
    let (_, meta) = iart_model::read_weights(&out.join("models/sim-dagger/v3.onnx")).unwrap();
    assert!(
        meta.provenance["members"].as_u64().unwrap() > 1,
        "{:?}",
        meta.provenance
    );
    assert_eq!(v["retrain"]["warm_start"], false);
    assert_eq!(
        v["retrain"]["iterations"].as_array().map(Vec::len),
        Some(a.iterations)
    );
    // The patient starts the first dagger session fresh; having had to override a return in it, they
    // start the second holding the key from the start of each return.
    let its = &v["retrain"]["iterations"];
    assert_eq!(its[0]["anticipating_from_start"], false);
    assert!(
        its[0]["overrides_returning"].as_u64().unwrap() > 0,
        "the line's 12 s session has returns the model assists: {its}"
    );
    assert_eq!(its[1]["anticipating_from_start"], true, "{its}");
    for f in [
        "data/sim-dagger/demo-1.csv",
        "data/sim-dagger/dagger-1.json",
        "data/sim-dagger/dagger-2.csv",
        "report.md",
        "summary.json",
        "test-modified.csv",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("62.18") && md.contains("28.25"),
        "paper's numbers beside ours"
    );
    if r.policies
        .iter()
        .filter(|p| p.e_episode_mean.is_some())
        .count()
        > 0
    {
        assert!(std::fs::read(out.join("e_assisted.png"))
            .unwrap()
            .starts_with(b"\x89PNG"));
    }
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(again["overrides"], v["overrides"]);
}

#[test]
fn episode_means_count_each_assistance_episode_once_over_its_tracking_rows() {
    use iart::experiments::dagger::e_episode_mean;
    use iart_data::recording::Row;
    let row = |e: f32, track: bool| Row {
        seq: 0,
        t: 0.0,
        features: [e, 0.0, 0.0, e, 40.0, 10.0, if track { 1.0 } else { 0.0 }],
        pos: [0.0; 3],
        label: 0,
        p_assist: f32::NAN,
        assist: 0,
        source: 0,
    };
    // Episodes: rows 1–3 (e 2, 4, 6 → 4), rows 5–6 (e 10 tracking, then a returning row → 10), row 8
    // returning only (nothing), row 10 to the end (e 1).
    let es = [0.0, 2.0, 4.0, 6.0, 0.0, 10.0, 50.0, 0.0, 50.0, 0.0, 1.0];
    let track = [
        true, true, true, true, true, true, false, true, false, true, true,
    ];
    let assist = [
        false, true, true, true, false, true, true, false, true, false, true,
    ];
    let rows: Vec<Row> = es.iter().zip(track).map(|(&e, t)| row(e, t)).collect();
    let means = e_episode_mean(&rows, &assist);
    assert_eq!(means.len(), 3, "{means:?}");
    for (m, want) in means.iter().zip([4.0, 10.0, 1.0]) {
        assert!((m - want).abs() < 1e-9, "{means:?}");
    }
}
