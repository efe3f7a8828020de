//! A model file that is not a valid `iart-lstm-v1` model is refused by `read_meta`, `read_weights`
//! and `load_policy`, and every message names the file and what is wrong. Bad files are made by
//! writing a good one and mutating its protobuf with `iart_model::proto`.

use std::path::{Path, PathBuf};

use iart_infer::load_policy;
use iart_model::proto::{Dimension, ModelProto};
use iart_model::{
    keys, onnx_bytes, read_meta, read_weights, synthetic_meta, Backend, LstmWeights, ModelError,
};
use prost::Message;

fn good_proto() -> ModelProto {
    let bytes = onnx_bytes(&LstmWeights::random(4, 0.5, 7), &synthetic_meta(4, 7)).unwrap();
    ModelProto::decode(bytes.as_slice()).unwrap()
}

fn write(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

fn set_meta(proto: &mut ModelProto, key: &str, value: &str) {
    proto
        .metadata_props
        .iter_mut()
        .find(|e| e.key == key)
        .unwrap()
        .value = value.into();
}

/// Every entry point refuses `path`; returns the `read_meta` message after checking all three name the file.
fn refused(path: &Path) -> String {
    let shown = path.display().to_string();
    let e1 = read_meta(path).unwrap_err();
    let e2 = read_weights(path).unwrap_err();
    let e3 = load_policy(path, Backend::Tract)
        .err()
        .expect("load_policy must refuse");
    for e in [&e1, &e2, &e3] {
        assert!(
            e.to_string().contains(&shown),
            "message does not name {shown}: {e}"
        );
    }
    e1.to_string()
}

#[test]
fn model_refuses_missing_metadata_key() {
    let dir = tempfile::tempdir().unwrap();
    for key in keys::REQUIRED {
        let mut proto = good_proto();
        proto.metadata_props.retain(|e| e.key != key);
        let path = write(&dir, &format!("missing_{key}.onnx"), &proto.encode_to_vec());
        let msg = refused(&path);
        assert!(msg.contains(&format!("`{key}` is missing")), "{msg}");
        assert!(
            matches!(read_meta(&path), Err(ModelError::MissingMeta { key: k, .. }) if k == key)
        );
    }
}

#[test]
fn model_refuses_wrong_feature_list() {
    let dir = tempfile::tempdir().unwrap();
    for bad in [
        "ex,ey,ez,e,v,rc,is_track",
        "ex,ey,ez,e,rc,v",
        "ex,ey,ez,e,rc,v,is_track,extra",
    ] {
        let mut proto = good_proto();
        set_meta(&mut proto, keys::FEATURES, bad);
        let path = write(&dir, "features.onnx", &proto.encode_to_vec());
        let msg = refused(&path);
        assert!(
            msg.contains(bad) && msg.contains("ex,ey,ez,e,rc,v,is_track"),
            "{msg}"
        );
    }
}

#[test]
fn model_refuses_bad_metadata_values() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (keys::FORMAT, "iart-lstm-v0", "expected \"iart-lstm-v1\""),
        (keys::WINDOW, "thirty", "not an integer"),
        (keys::WINDOW, "0", "at least 1"),
        (keys::RATE_HZ, "-30", "> 0"),
        (keys::THRESHOLD, "1.5", "between 0 and 1"),
        (keys::RC_MAX, "inf", "finite"),
        (keys::MEAN, "[0,0,0]", "has 3 entries"),
        (keys::MEAN, "zero", "not a JSON array"),
        (keys::STD, "[1,1,1,1,-2,1,1]", "entry for `rc`"),
        (keys::HIDDEN, "5", "hidden_size"),
        (keys::PROVENANCE, "[1,2]", "JSON object"),
    ];
    for (key, value, what) in cases {
        let mut proto = good_proto();
        set_meta(&mut proto, key, value);
        let path = write(&dir, "bad_value.onnx", &proto.encode_to_vec());
        let msg = refused(&path);
        assert!(msg.contains(what), "{key}={value}: {msg}");
    }
}

#[test]
fn model_refuses_wrong_input_shape() {
    let dir = tempfile::tempdir().unwrap();
    // [batch, 29, 7] while iart.window is 30.
    let mut proto = good_proto();
    let dims = &mut proto.graph.as_mut().unwrap().input[0]
        .r#type
        .as_mut()
        .unwrap()
        .tensor_type
        .as_mut()
        .unwrap();
    dims.shape.as_mut().unwrap().dim[1] = Dimension::fixed(29);
    let path = write(&dir, "window29.onnx", &proto.encode_to_vec());
    let msg = refused(&path);
    assert!(
        msg.contains("[batch, 29, 7]") && msg.contains("[B, 30, 7]"),
        "{msg}"
    );

    // Rank 2.
    let mut proto = good_proto();
    let shape = proto.graph.as_mut().unwrap().input[0]
        .r#type
        .as_mut()
        .unwrap()
        .tensor_type
        .as_mut()
        .unwrap();
    shape.shape.as_mut().unwrap().dim.pop();
    let path = write(&dir, "rank2.onnx", &proto.encode_to_vec());
    assert!(refused(&path).contains("[batch, 30]"));

    // Fixed batch of 1.
    let mut proto = good_proto();
    let shape = proto.graph.as_mut().unwrap().input[0]
        .r#type
        .as_mut()
        .unwrap()
        .tensor_type
        .as_mut()
        .unwrap();
    shape.shape.as_mut().unwrap().dim[0] = Dimension::fixed(1);
    let path = write(&dir, "batch1.onnx", &proto.encode_to_vec());
    assert!(refused(&path).contains("symbolic batch"));
}

#[test]
fn model_refuses_wrong_output_shape() {
    let dir = tempfile::tempdir().unwrap();
    let mut proto = good_proto();
    let out = proto.graph.as_mut().unwrap().output[0]
        .r#type
        .as_mut()
        .unwrap()
        .tensor_type
        .as_mut()
        .unwrap();
    out.shape.as_mut().unwrap().dim[1] = Dimension::fixed(2);
    let path = write(&dir, "out2.onnx", &proto.encode_to_vec());
    let msg = refused(&path);
    assert!(
        msg.contains("output") && msg.contains("[batch, 2]") && msg.contains("[B, 1]"),
        "{msg}"
    );
}

#[test]
fn model_refuses_graph_constants_that_disagree_with_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let mut proto = good_proto();
    let mean = proto
        .graph
        .as_mut()
        .unwrap()
        .initializer
        .iter_mut()
        .find(|t| t.name == "mean")
        .unwrap();
    mean.float_data[0] += 1.0;
    let path = write(&dir, "mean.onnx", &proto.encode_to_vec());
    assert!(refused(&path).contains("differs from iart.mean"));

    let mut proto = good_proto();
    proto.graph.as_mut().unwrap().node.swap(1, 2);
    let path = write(&dir, "order.onnx", &proto.encode_to_vec());
    assert!(refused(&path).contains("expected the iart-lstm-v1 chain"));
}

/// A good file with one weight of initializer `tensor` replaced by `value`.
fn with_bad_weight(tensor: &str, value: f32) -> Vec<u8> {
    let mut proto = good_proto();
    let t = proto
        .graph
        .as_mut()
        .unwrap()
        .initializer
        .iter_mut()
        .find(|t| t.name == tensor)
        .unwrap();
    t.float_data[0] = value;
    proto.encode_to_vec()
}

#[test]
fn model_refuses_nan_or_infinite_weights() {
    let dir = tempfile::tempdir().unwrap();
    for (tensor, value, named) in [
        ("R", f32::NAN, "`r`"),
        ("W", f32::INFINITY, "`w`"),
        ("W_out", f32::NEG_INFINITY, "`w_out`"),
        ("b_out", f32::NAN, "`b_out`"),
    ] {
        let path = write(&dir, "nan.onnx", &with_bad_weight(tensor, value));
        let msg = refused(&path);
        assert!(
            msg.contains(named) && msg.contains("NaN or infinity"),
            "{tensor}: {msg}"
        );
        assert!(matches!(
            read_meta(&path).unwrap_err(),
            ModelError::NonFinite { .. }
        ));
    }
}

#[test]
fn model_refuses_truncated_file() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = good_proto().encode_to_vec();
    let path = write(&dir, "truncated.onnx", &bytes[..bytes.len() / 2]);
    let msg = refused(&path);
    assert!(msg.contains("not an ONNX model"), "{msg}");
}

#[test]
fn model_refuses_garbage_and_empty_files() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(
        &dir,
        "garbage.onnx",
        b"this is a CSV file, not a model\n1,2,3\n",
    );
    refused(&path);
    let path = write(&dir, "empty.onnx", b"");
    assert!(refused(&path).contains("`iart.format` is missing"));
}

#[test]
fn model_refuses_nonexistent_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nope.onnx");
    let msg = refused(&path);
    assert!(msg.contains("cannot read model"), "{msg}");
}

#[test]
fn model_refuses_duplicate_metadata_key() {
    let dir = tempfile::tempdir().unwrap();
    let mut proto = good_proto();
    let extra = proto
        .metadata_props
        .iter()
        .find(|e| e.key == keys::THRESHOLD)
        .unwrap()
        .clone();
    proto.metadata_props.push(extra);
    let path = write(&dir, "dup.onnx", &proto.encode_to_vec());
    assert!(refused(&path).contains("more than once"));
}
