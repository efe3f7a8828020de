//! The model registry: numbered versions, `current` in the server's format, promote / rollback, and
//! models that fail to load are never registered or promoted.

use crate::dagger_util;

use dagger_util::*;
use iart::registry::{Registry, RegistryError};

fn setup() -> (tempfile::TempDir, Registry, Vec<iart_data::recording::Row>) {
    let dir = tempfile::tempdir().unwrap();
    let rows = iart::sim_cli::simulate_rows(&spec(12.0, 1)).unwrap();
    let reg = Registry::open(&dir.path().join("models"), "p1").unwrap();
    (dir, reg, rows)
}

fn current_text(reg: &Registry) -> String {
    std::fs::read_to_string(reg.dir().join("current")).unwrap()
}

#[test]
fn versions_are_numbered_and_current_is_what_the_server_resolves() {
    let (dir, reg, rows) = setup();
    let models = dir.path().join("models");
    register_model(&models, "p1", &rows, 1);
    register_model(&models, "p1", &rows, 2);
    assert_eq!(current_text(&reg), "v2.onnx\n");
    assert_eq!(
        iart_data::layout::resolve(&models, "p1", "").unwrap().name,
        "p1/v2.onnx"
    );
    let m = reg.manifest().unwrap();
    assert_eq!(
        m.models.iter().map(|e| e.version).collect::<Vec<_>>(),
        vec![1, 2]
    );
    assert_eq!(m.models[0].sha256.len(), 64);
    assert_ne!(m.models[0].sha256, m.models[1].sha256);

    let back = reg.rollback().unwrap();
    assert_eq!(back.file, "v1.onnx");
    assert_eq!(
        iart_data::layout::resolve(&models, "p1", "").unwrap().name,
        "p1/v1.onnx"
    );
    assert!(
        matches!(reg.rollback(), Err(RegistryError::NoRollback(_))),
        "nothing before v1"
    );
    reg.promote(2).unwrap();
    assert_eq!(current_text(&reg), "v2.onnx\n");
    assert!(matches!(
        reg.promote(7),
        Err(RegistryError::UnknownVersion { version: 7, .. })
    ));
    let mut files: Vec<String> = std::fs::read_dir(reg.dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(
        files,
        vec![".lock", "current", "manifest.json", "v1.onnx", "v2.onnx"],
        "no temporary files left (the writers' lock file stays)"
    );
}

#[test]
fn a_model_that_fails_to_load_is_never_registered_or_promoted() {
    let (dir, reg, rows) = setup();
    let models = dir.path().join("models");
    register_model(&models, "p1", &rows, 1);
    let before = tree(&models);
    let e = reg
        .add_bytes(b"not an onnx model", "import", None, serde_json::json!({}))
        .unwrap_err();
    assert!(matches!(e, RegistryError::Load { .. }), "{e}");
    assert!(
        e.to_string().contains("v2.onnx") && e.to_string().contains("not registered"),
        "{e}"
    );
    assert_eq!(
        tree(&models),
        before,
        "the failed file is removed and the manifest untouched"
    );

    // A registered file damaged afterwards: promote refuses it and `current` stays.
    register_model(&models, "p1", &rows, 1);
    reg.rollback().unwrap();
    assert_eq!(current_text(&reg), "v1.onnx\n");
    std::fs::write(reg.dir().join("v2.onnx"), b"garbage").unwrap();
    let e = reg.promote(2).unwrap_err().to_string();
    assert!(e.contains("v2.onnx") && e.contains("not promoted"), "{e}");
    assert_eq!(current_text(&reg), "v1.onnx\n");
}

#[test]
fn bad_patient_ids_and_foreign_manifests_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    assert!(matches!(
        Registry::open(dir.path(), "../etc"),
        Err(RegistryError::Patient(_))
    ));
    assert!(Registry::open(dir.path(), "").is_err());
    let reg = Registry::open(dir.path(), "p1").unwrap();
    std::fs::create_dir_all(reg.dir()).unwrap();
    std::fs::write(
        reg.dir().join("manifest.json"),
        r#"{"patient":"p2","models":[],"history":[]}"#,
    )
    .unwrap();
    let e = reg.manifest().unwrap_err().to_string();
    assert!(e.contains("manifest.json") && e.contains("p2"), "{e}");
}

#[test]
fn models_cli_lists_shows_promotes_and_rolls_back() {
    let (dir, _reg, rows) = setup();
    let models = dir.path().join("models");
    register_model(&models, "p1", &rows, 1);
    register_model(&models, "p1", &rows, 1);
    let run = |args: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_iart"))
            .arg("models")
            .args(args)
            .args(["--patient", "p1", "--models"])
            .arg(&models)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr),
        )
    };
    let (ok, out) = run(&["list"]);
    assert!(
        ok && out.contains("* v2.onnx") && out.contains("  v1.onnx"),
        "{out}"
    );
    let (ok, out) = run(&["show", "--version", "1"]);
    assert!(
        ok && out.contains("window 30 samples") && out.contains("evaluation"),
        "{out}"
    );
    // A model trained by the library (not `iart train`) carries no cross-validated estimate, and says so.
    assert!(out.contains("cross-validated estimate: none"), "{out}");
    let (ok, out) = run(&["rollback"]);
    assert!(ok && out.contains("current → v1.onnx"), "{out}");
    let (ok, out) = run(&["promote", "9"]);
    assert!(!ok && out.contains("no model v9"), "{out}");
}

#[test]
fn concurrent_registrations_and_promotions_all_land() {
    use iart_model::{random_meta, random_weights};
    let dir = tempfile::tempdir().unwrap();
    let models = dir.path().join("models");
    let n = 6usize;
    let barrier = std::sync::Barrier::new(n);
    // n writers register at the same instant (as n `iart retrain`s would), then each promotes its own
    // version and stores an evaluation with it.
    let added: Vec<(u32, String)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..n)
            .map(|i| {
                let (models, barrier) = (&models, &barrier);
                s.spawn(move || {
                    let reg = Registry::open(models, "p1").unwrap();
                    let (w, m) = (random_weights(8, i as u64), random_meta(8, 5, i as u64));
                    barrier.wait();
                    let e = reg
                        .add(&w, &m, "train", None, serde_json::json!({ "writer": i }))
                        .unwrap();
                    reg.promote(e.version).unwrap();
                    reg.set_evaluation(e.version, serde_json::json!({ "by": i }))
                        .unwrap();
                    (e.version, e.sha256)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let reg = Registry::open(&models, "p1").unwrap();
    let m = reg.manifest().unwrap();
    let mut versions: Vec<u32> = m.models.iter().map(|e| e.version).collect();
    versions.sort();
    assert_eq!(versions, (1..=n as u32).collect::<Vec<_>>(), "{m:?}");
    for (v, sha) in &added {
        let e = reg.entry(*v).unwrap();
        assert_eq!(&e.sha256, sha);
        assert!(e.evaluation.is_some(), "v{v}'s evaluation was kept");
        let bytes = std::fs::read(reg.path_of(&e.file)).unwrap();
        assert_eq!(
            &hex_sha256(&bytes),
            sha,
            "v{v}'s file is the one registered"
        );
    }
    assert_eq!(m.history.len(), n, "every promotion is in the history");
    let current = reg.current().unwrap().unwrap();
    assert!(m.models.iter().any(|e| e.file == current));
}

fn hex_sha256(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}
