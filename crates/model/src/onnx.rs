//! Writes and reads the `iart-lstm-v1` ONNX file: builds the graph from [`LstmWeights`] and
//! [`ModelMeta`], and on the way back decodes the protobuf, parses and range-checks every metadata
//! key, and checks that the graph is exactly the iART graph with constants that agree with the
//! metadata, so that every backend and [`super::reference_forward`] compute the same function.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use prost::Message;

use super::proto::*;
use super::{LstmWeights, ModelError, ModelMeta, FEATURES, N_FEATURES, RC_INDEX};

/// Value of the `iart.format` metadata key.
pub const FORMAT: &str = "iart-lstm-v1";
/// Default-domain opset the writer imports (supported by tract 0.23 and ONNX Runtime ≥ 1.31).
pub const OPSET: i64 = 17;
/// ONNX IR version the writer targets.
const IR_VERSION: i64 = 8;
/// Graph input name.
const INPUT: &str = "x";
/// Graph output name.
const OUTPUT: &str = "p_assist";
/// Symbolic name of the batch axis.
const BATCH: &str = "batch";
/// Op types of the graph, in order.
const OPS: [&str; 8] = [
    "Min",
    "Sub",
    "Div",
    "Transpose",
    "LSTM",
    "Squeeze",
    "Gemm",
    "Sigmoid",
];

/// Metadata keys of the format (all required).
pub mod keys {
    /// Always [`super::FORMAT`].
    pub const FORMAT: &str = "iart.format";
    /// Samples per window.
    pub const WINDOW: &str = "iart.window";
    /// Sample rate in Hz.
    pub const RATE_HZ: &str = "iart.rate_hz";
    /// Decision threshold on P(assist).
    pub const THRESHOLD: &str = "iart.threshold";
    /// Clamp of the radius of curvature.
    pub const RC_MAX: &str = "iart.rc_max";
    /// Comma-separated feature order.
    pub const FEATURES: &str = "iart.features";
    /// JSON array of 7 means.
    pub const MEAN: &str = "iart.mean";
    /// JSON array of 7 standard deviations.
    pub const STD: &str = "iart.std";
    /// LSTM hidden size.
    pub const HIDDEN: &str = "iart.hidden";
    /// JSON object describing where the model came from.
    pub const PROVENANCE: &str = "iart.provenance";
    /// Every required key, in the order the writer emits them.
    pub const REQUIRED: [&str; 10] = [
        FORMAT, WINDOW, RATE_HZ, THRESHOLD, RC_MAX, FEATURES, MEAN, STD, HIDDEN, PROVENANCE,
    ];
}

/// Writes the model to `path` (see the crate docs for the format).
pub fn write_onnx(path: &Path, weights: &LstmWeights, meta: &ModelMeta) -> Result<(), ModelError> {
    let bytes = build(path, weights, meta)?;
    std::fs::write(path, bytes).map_err(|source| ModelError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// The bytes [`write_onnx`] would write.
pub fn onnx_bytes(weights: &LstmWeights, meta: &ModelMeta) -> Result<Vec<u8>, ModelError> {
    build(Path::new("<in-memory>"), weights, meta)
}

/// Reads and validates `path`, returning its metadata (the graph is checked too).
pub fn read_meta(path: &Path) -> Result<ModelMeta, ModelError> {
    let bytes = read_file(path)?;
    Ok(parse(path, &bytes)?.1)
}

/// Reads and validates `path`, returning its weights and metadata (for warm-start fine-tuning).
pub fn read_weights(path: &Path) -> Result<(LstmWeights, ModelMeta), ModelError> {
    read_weights_bytes(path, &read_file(path)?)
}

/// As [`read_weights`], on the file's bytes (`path` names them in errors).
pub fn read_weights_bytes(
    path: &Path,
    bytes: &[u8],
) -> Result<(LstmWeights, ModelMeta), ModelError> {
    let (_, meta, weights) = parse(path, bytes)?;
    Ok((weights, meta))
}

pub fn read_file(path: &Path) -> Result<Vec<u8>, ModelError> {
    std::fs::read(path).map_err(|source| ModelError::Read {
        path: path.to_path_buf(),
        source,
    })
}

// ---------------------------------------------------------------------------------------------
// Writing

fn build(path: &Path, weights: &LstmWeights, meta: &ModelMeta) -> Result<Vec<u8>, ModelError> {
    let invalid = |reason: String| ModelError::Invalid {
        path: path.to_path_buf(),
        reason,
    };
    weights.check_sizes().map_err(invalid)?;
    if weights.input != N_FEATURES {
        return Err(invalid(format!(
            "weights.input is {}, iART models take {N_FEATURES} features",
            weights.input
        )));
    }
    if weights.hidden != meta.hidden {
        return Err(invalid(format!(
            "weights.hidden is {} but meta.hidden is {}",
            weights.hidden, meta.hidden
        )));
    }
    if let Some(name) = non_finite_tensor(weights) {
        return Err(invalid(format!(
            "weights.{name} contains a non-finite value"
        )));
    }
    let props = meta_props(meta).map_err(|e| invalid(e.to_string()))?;
    // Round-trip through the parser so the writer can never emit a file the reader refuses.
    let lookup: HashMap<&str, &str> = props.iter().map(|(k, v)| (*k, v.as_str())).collect();
    let parsed = parse_meta(&lookup).map_err(|issue| invalid(issue.to_string()))?;
    if parsed != *meta {
        return Err(invalid(
            "metadata does not survive a text round trip".into(),
        ));
    }

    let model = ModelProto {
        ir_version: IR_VERSION,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        producer_name: "iart".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: String::new(),
        graph: Some(graph(weights, meta)),
        metadata_props: props
            .into_iter()
            .map(|(key, value)| StringStringEntryProto {
                key: key.into(),
                value,
            })
            .collect(),
    };
    Ok(model.encode_to_vec())
}

fn meta_props(meta: &ModelMeta) -> Result<Vec<(&'static str, String)>, serde_json::Error> {
    Ok(vec![
        (keys::FORMAT, FORMAT.to_string()),
        (keys::WINDOW, meta.window.to_string()),
        (keys::RATE_HZ, meta.rate_hz.to_string()),
        (keys::THRESHOLD, meta.threshold.to_string()),
        (keys::RC_MAX, meta.rc_max.to_string()),
        (keys::FEATURES, meta.features.join(",")),
        (keys::MEAN, serde_json::to_string(&meta.mean)?),
        (keys::STD, serde_json::to_string(&meta.std)?),
        (keys::HIDDEN, meta.hidden.to_string()),
        (keys::PROVENANCE, serde_json::to_string(&meta.provenance)?),
    ])
}

fn float_tensor(name: &str, dims: &[usize], data: &[f32]) -> TensorProto {
    TensorProto {
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: DT_FLOAT,
        float_data: data.to_vec(),
        name: name.into(),
        ..Default::default()
    }
}

fn node(op: &str, inputs: &[&str], outputs: &[&str], attribute: Vec<AttributeProto>) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: outputs.iter().map(|s| s.to_string()).collect(),
        name: op.to_lowercase(),
        op_type: op.into(),
        attribute,
        ..Default::default()
    }
}

fn attr_int(name: &str, i: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: ATTR_INT,
        i,
        ..Default::default()
    }
}

fn attr_ints(name: &str, ints: &[i64]) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: ATTR_INTS,
        ints: ints.to_vec(),
        ..Default::default()
    }
}

fn value_info(name: &str, dims: Vec<Dimension>) -> ValueInfoProto {
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(TypeProtoTensor {
                elem_type: DT_FLOAT,
                shape: Some(TensorShapeProto { dim: dims }),
            }),
            denotation: String::new(),
        }),
        doc_string: String::new(),
    }
}

/// The clamp vector of the `Min` node: `rc_max` at [`RC_INDEX`], `f32::MAX` elsewhere.
fn clamp_vector(rc_max: f32) -> [f32; N_FEATURES] {
    let mut clamp = [f32::MAX; N_FEATURES];
    clamp[RC_INDEX] = rc_max;
    clamp
}

fn graph(weights: &LstmWeights, meta: &ModelMeta) -> GraphProto {
    let (h, i) = (weights.hidden, weights.input);
    let initializer = vec![
        float_tensor("clamp", &[N_FEATURES], &clamp_vector(meta.rc_max)),
        float_tensor("mean", &[N_FEATURES], &meta.mean),
        float_tensor("std", &[N_FEATURES], &meta.std),
        float_tensor("W", &[1, 4 * h, i], &weights.w),
        float_tensor("R", &[1, 4 * h, h], &weights.r),
        float_tensor("B", &[1, 8 * h], &weights.b),
        TensorProto {
            dims: vec![1],
            data_type: DT_INT64,
            int64_data: vec![0],
            name: "squeeze_axes".into(),
            ..Default::default()
        },
        float_tensor("W_out", &[h, 1], &weights.w_out),
        float_tensor("b_out", &[1], &[weights.b_out]),
    ];
    let node = vec![
        node("Min", &[INPUT, "clamp"], &["x_clamped"], vec![]),
        node("Sub", &["x_clamped", "mean"], &["x_centered"], vec![]),
        node("Div", &["x_centered", "std"], &["x_norm"], vec![]),
        node(
            "Transpose",
            &["x_norm"],
            &["x_seq"],
            vec![attr_ints("perm", &[1, 0, 2])],
        ),
        node(
            "LSTM",
            &["x_seq", "W", "R", "B"],
            &["", "h_last"],
            vec![attr_int("hidden_size", h as i64), attr_int("layout", 0)],
        ),
        node("Squeeze", &["h_last", "squeeze_axes"], &["h"], vec![]),
        node("Gemm", &["h", "W_out", "b_out"], &["logit"], vec![]),
        node("Sigmoid", &["logit"], &[OUTPUT], vec![]),
    ];
    GraphProto {
        node,
        name: "iart_lstm".into(),
        initializer,
        doc_string: String::new(),
        input: vec![value_info(
            INPUT,
            vec![
                Dimension::symbol(BATCH),
                Dimension::fixed(meta.window as i64),
                Dimension::fixed(N_FEATURES as i64),
            ],
        )],
        output: vec![value_info(
            OUTPUT,
            vec![Dimension::symbol(BATCH), Dimension::fixed(1)],
        )],
        value_info: vec![],
    }
}

/// The first weight tensor (`w`, `r`, `b`, `w_out`, `b_out`) holding a NaN or an infinity: the writer
/// and the reader both refuse such weights, since every output of the model would be NaN.
fn non_finite_tensor(weights: &LstmWeights) -> Option<&'static str> {
    [
        ("w", weights.w.as_slice()),
        ("r", &weights.r),
        ("b", &weights.b),
        ("w_out", &weights.w_out),
        ("b_out", std::slice::from_ref(&weights.b_out)),
    ]
    .into_iter()
    .find(|(_, v)| v.iter().any(|x| !x.is_finite()))
    .map(|(name, _)| name)
}

// ---------------------------------------------------------------------------------------------
// Reading

/// Decodes and validates a whole file: `(proto, meta, weights)`.
pub fn parse(
    path: &Path,
    bytes: &[u8],
) -> Result<(ModelProto, ModelMeta, LstmWeights), ModelError> {
    let proto = ModelProto::decode(bytes).map_err(|source| ModelError::Decode {
        path: path.to_path_buf(),
        source,
    })?;
    let mut props: HashMap<&str, &str> = HashMap::new();
    for entry in &proto.metadata_props {
        if props
            .insert(entry.key.as_str(), entry.value.as_str())
            .is_some()
            && entry.key.starts_with("iart.")
        {
            return Err(ModelError::BadMeta {
                path: path.to_path_buf(),
                key: keys::REQUIRED
                    .iter()
                    .find(|k| **k == entry.key)
                    .copied()
                    .unwrap_or("iart.*"),
                value: entry.value.clone(),
                reason: "key appears more than once".into(),
            });
        }
    }
    let meta = parse_meta(&props).map_err(|issue| issue.into_error(path))?;
    let graph_err = |reason: String| ModelError::Graph {
        path: path.to_path_buf(),
        reason,
    };
    let graph = proto
        .graph
        .as_ref()
        .ok_or_else(|| graph_err("file has no graph".into()))?;
    let weights = check_graph(graph, &meta).map_err(graph_err)?;
    if let Some(tensor) = non_finite_tensor(&weights) {
        return Err(ModelError::NonFinite {
            path: path.to_path_buf(),
            tensor,
        });
    }
    Ok((proto, meta, weights))
}

/// A metadata problem, before the file name is attached.
#[derive(Debug)]
enum MetaIssue {
    Missing(&'static str),
    Bad {
        key: &'static str,
        value: String,
        reason: String,
    },
    Features(String),
}

impl std::fmt::Display for MetaIssue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MetaIssue::Missing(key) => write!(f, "metadata key `{key}` is missing"),
            MetaIssue::Bad { key, value, reason } => {
                write!(f, "metadata `{key}` = {value:?} is invalid: {reason}")
            }
            MetaIssue::Features(found) => write!(
                f,
                "features are {found:?}, expected {:?}",
                FEATURES.join(",")
            ),
        }
    }
}

impl MetaIssue {
    fn into_error(self, path: &Path) -> ModelError {
        let path: PathBuf = path.to_path_buf();
        match self {
            MetaIssue::Missing(key) => ModelError::MissingMeta { path, key },
            MetaIssue::Bad { key, value, reason } => ModelError::BadMeta {
                path,
                key,
                value,
                reason,
            },
            MetaIssue::Features(found) => ModelError::Features { path, found },
        }
    }
}

fn parse_meta(props: &HashMap<&str, &str>) -> Result<ModelMeta, MetaIssue> {
    let get = |key: &'static str| props.get(key).copied().ok_or(MetaIssue::Missing(key));
    let bad = |key: &'static str, value: &str, reason: &str| MetaIssue::Bad {
        key,
        value: value.to_string(),
        reason: reason.to_string(),
    };
    // Check presence of every key first, so a file from another tool reports the first missing one.
    for key in keys::REQUIRED {
        get(key)?;
    }
    let format = get(keys::FORMAT)?;
    if format != FORMAT {
        return Err(bad(keys::FORMAT, format, &format!("expected {FORMAT:?}")));
    }
    let positive_int = |key: &'static str| -> Result<usize, MetaIssue> {
        let v = get(key)?;
        match v.trim().parse::<usize>() {
            Ok(n) if n >= 1 => Ok(n),
            Ok(_) => Err(bad(key, v, "must be at least 1")),
            Err(e) => Err(bad(key, v, &format!("not an integer ({e})"))),
        }
    };
    let float = |key: &'static str, ok: fn(f32) -> bool, range: &str| -> Result<f32, MetaIssue> {
        let v = get(key)?;
        match v.trim().parse::<f32>() {
            Ok(x) if x.is_finite() && ok(x) => Ok(x),
            Ok(_) => Err(bad(key, v, &format!("must be finite and {range}"))),
            Err(e) => Err(bad(key, v, &format!("not a number ({e})"))),
        }
    };
    let vector =
        |key: &'static str, ok: fn(f32) -> bool, range: &str| -> Result<[f32; 7], MetaIssue> {
            let v = get(key)?;
            let values: Vec<f64> = serde_json::from_str(v)
                .map_err(|e| bad(key, v, &format!("not a JSON array of numbers ({e})")))?;
            if values.len() != N_FEATURES {
                return Err(bad(
                    key,
                    v,
                    &format!("has {} entries, expected {N_FEATURES}", values.len()),
                ));
            }
            let mut out = [0.0f32; N_FEATURES];
            for (slot, (x, name)) in out.iter_mut().zip(values.iter().zip(FEATURES)) {
                let x32 = *x as f32;
                if !x32.is_finite() || !ok(x32) {
                    return Err(bad(
                        key,
                        v,
                        &format!("entry for `{name}` is {x}, must be finite and {range}"),
                    ));
                }
                *slot = x32;
            }
            Ok(out)
        };

    let window = positive_int(keys::WINDOW)?;
    let rate_hz = float(keys::RATE_HZ, |x| x > 0.0, "> 0")?;
    let threshold = float(
        keys::THRESHOLD,
        |x| x > 0.0 && x < 1.0,
        "strictly between 0 and 1",
    )?;
    let rc_max = float(keys::RC_MAX, |x| x > 0.0, "> 0")?;
    let features_text = get(keys::FEATURES)?;
    let features: Vec<String> = features_text.split(',').map(|s| s.to_string()).collect();
    if features.len() != FEATURES.len() || features.iter().zip(FEATURES).any(|(a, b)| a != b) {
        return Err(MetaIssue::Features(features_text.to_string()));
    }
    let mean = vector(keys::MEAN, |_| true, "any value")?;
    let std = vector(keys::STD, |x| x > 0.0, "> 0")?;
    let hidden = positive_int(keys::HIDDEN)?;
    let prov_text = get(keys::PROVENANCE)?;
    let provenance = match serde_json::from_str::<serde_json::Value>(prov_text) {
        Ok(serde_json::Value::Object(map)) => map,
        Ok(_) => return Err(bad(keys::PROVENANCE, prov_text, "must be a JSON object")),
        Err(e) => return Err(bad(keys::PROVENANCE, prov_text, &format!("not JSON ({e})"))),
    };
    Ok(ModelMeta {
        window,
        rate_hz,
        threshold,
        rc_max,
        features,
        mean,
        std,
        hidden,
        provenance,
    })
}

/// Describes a shape for messages: `[batch, 30, 7]`, `?` for an unknown axis.
fn shape_text(dims: &[Dimension]) -> String {
    let parts: Vec<String> = dims
        .iter()
        .map(|d| match &d.value {
            Some(DimensionValue::DimValue(v)) => v.to_string(),
            Some(DimensionValue::DimParam(p)) => p.clone(),
            None => "?".into(),
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

/// Checks a graph input/output: float, shape `[symbolic batch, rest...]`.
fn check_io(what: &str, vi: &ValueInfoProto, rest: &[usize]) -> Result<(), String> {
    let expected = format!(
        "[B, {}]",
        rest.iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let tensor = vi
        .r#type
        .as_ref()
        .and_then(|t| t.tensor_type.as_ref())
        .ok_or_else(|| format!("graph {what} `{}` is not a tensor", vi.name))?;
    if tensor.elem_type != DT_FLOAT {
        return Err(format!(
            "graph {what} `{}` has element type {}, expected float (1)",
            vi.name, tensor.elem_type
        ));
    }
    let dims = tensor
        .shape
        .as_ref()
        .map(|s| s.dim.as_slice())
        .unwrap_or(&[]);
    let shape_ok = dims.len() == rest.len() + 1
        && matches!(&dims[0].value, Some(DimensionValue::DimParam(_)) | None)
        && dims[1..].iter().zip(rest).all(
            |(d, &want)| matches!(d.value, Some(DimensionValue::DimValue(v)) if v == want as i64),
        );
    if !shape_ok {
        return Err(format!(
            "graph {what} `{}` has shape {}, expected {expected} with a symbolic batch axis B",
            vi.name,
            shape_text(dims)
        ));
    }
    Ok(())
}

/// Float contents of an initializer, from `float_data` or little-endian `raw_data`.
fn tensor_floats(t: &TensorProto) -> Result<Vec<f32>, String> {
    if t.data_type != DT_FLOAT {
        return Err(format!(
            "tensor `{}` has element type {}, expected float (1)",
            t.name, t.data_type
        ));
    }
    let count: i64 = t.dims.iter().product();
    let data: Vec<f32> = if !t.float_data.is_empty() {
        t.float_data.clone()
    } else if t.raw_data.len().is_multiple_of(4) {
        t.raw_data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    } else {
        return Err(format!(
            "tensor `{}` raw_data is {} bytes, not a multiple of 4",
            t.name,
            t.raw_data.len()
        ));
    };
    if data.len() as i64 != count {
        return Err(format!(
            "tensor `{}` has {} values for dims {:?}",
            t.name,
            data.len(),
            t.dims
        ));
    }
    Ok(data)
}

fn attr<'a>(node: &'a NodeProto, name: &str) -> Option<&'a AttributeProto> {
    node.attribute.iter().find(|a| a.name == name)
}

/// Checks the graph is the iART graph and returns its weights.
fn check_graph(graph: &GraphProto, meta: &ModelMeta) -> Result<LstmWeights, String> {
    let inits: HashMap<&str, &TensorProto> = graph
        .initializer
        .iter()
        .map(|t| (t.name.as_str(), t))
        .collect();
    // Inputs that are not initializers (IR < 4 files list initializers as inputs too).
    let inputs: Vec<&ValueInfoProto> = graph
        .input
        .iter()
        .filter(|vi| !inits.contains_key(vi.name.as_str()))
        .collect();
    if inputs.len() != 1 {
        return Err(format!(
            "graph has {} inputs, expected exactly 1 ([B, window, 7])",
            inputs.len()
        ));
    }
    if graph.output.len() != 1 {
        return Err(format!(
            "graph has {} outputs, expected exactly 1 ([B, 1])",
            graph.output.len()
        ));
    }
    check_io("input", inputs[0], &[meta.window, N_FEATURES])?;
    check_io("output", &graph.output[0], &[1])?;

    let ops: Vec<&str> = graph.node.iter().map(|n| n.op_type.as_str()).collect();
    if ops != OPS
        || graph
            .node
            .iter()
            .any(|n| !n.domain.is_empty() && n.domain != "ai.onnx")
    {
        return Err(format!(
            "graph is {ops:?}, expected the iart-lstm-v1 chain {OPS:?}"
        ));
    }
    let [min, sub, div, transpose, lstm, squeeze, gemm, sigmoid] =
        [0, 1, 2, 3, 4, 5, 6, 7].map(|i| &graph.node[i]);
    // Each node must feed the next one, starting at the input and ending at the output.
    let chain_ok = min.input.first() == Some(&inputs[0].name)
        && [
            (min, sub),
            (sub, div),
            (div, transpose),
            (transpose, lstm),
            (squeeze, gemm),
            (gemm, sigmoid),
        ]
        .iter()
        .all(|(a, b)| !a.output.is_empty() && a.output.first() == b.input.first())
        && lstm
            .output
            .get(1)
            .is_some_and(|y_h| Some(y_h) == squeeze.input.first() && !y_h.is_empty())
        && sigmoid.output.first() == Some(&graph.output[0].name);
    if !chain_ok {
        return Err("graph nodes are not wired input → Min → Sub → Div → Transpose → LSTM.Y_h → Squeeze → Gemm → Sigmoid → output".into());
    }
    let constant = |node: &NodeProto, idx: usize| -> Result<Vec<f32>, String> {
        let name = node
            .input
            .get(idx)
            .filter(|s| !s.is_empty())
            .ok_or_else(|| format!("{} node has no input #{idx}", node.op_type))?;
        let t = inits
            .get(name.as_str())
            .ok_or_else(|| format!("{} input `{name}` is not an initializer", node.op_type))?;
        tensor_floats(t)
    };
    let same = |a: &[f32], b: &[f32]| {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    };
    if !same(&constant(min, 1)?, &clamp_vector(meta.rc_max)) {
        return Err(format!("Min constant is not the rc clamp [f32::MAX…, rc_max = {} at index {RC_INDEX}] of iart.rc_max", meta.rc_max));
    }
    if !same(&constant(sub, 1)?, &meta.mean) {
        return Err("Sub constant differs from iart.mean".into());
    }
    if !same(&constant(div, 1)?, &meta.std) {
        return Err("Div constant differs from iart.std".into());
    }
    if attr(transpose, "perm").map(|a| a.ints.as_slice()) != Some(&[1, 0, 2]) {
        return Err("Transpose perm is not [1, 0, 2]".into());
    }

    // LSTM: layout 0, forward, default activations, no clip / peepholes / initial state.
    let h = meta.hidden;
    let hidden_attr = attr(lstm, "hidden_size").map(|a| a.i);
    if hidden_attr != Some(h as i64) {
        return Err(format!(
            "LSTM hidden_size is {hidden_attr:?}, iart.hidden is {h}"
        ));
    }
    if attr(lstm, "layout").is_some_and(|a| a.i != 0) {
        return Err("LSTM layout is not 0".into());
    }
    if attr(lstm, "direction").is_some_and(|a| a.s != b"forward") {
        return Err("LSTM direction is not forward".into());
    }
    if let Some(a) = attr(lstm, "activations") {
        let names: Vec<&[u8]> = a.strings.iter().map(|s| s.as_slice()).collect();
        if names != [b"Sigmoid".as_slice(), b"Tanh", b"Tanh"] {
            return Err("LSTM activations are not the default Sigmoid, Tanh, Tanh".into());
        }
    }
    if attr(lstm, "clip").is_some() || attr(lstm, "input_forget").is_some_and(|a| a.i != 0) {
        return Err("LSTM uses clip or input_forget, which iart-lstm-v1 does not".into());
    }
    if lstm.input.len() > 4 && lstm.input[4..].iter().any(|s| !s.is_empty()) {
        return Err(
            "LSTM has sequence_lens / initial state / peephole inputs, which iart-lstm-v1 does not"
                .into(),
        );
    }
    let sized =
        |node: &NodeProto, idx: usize, want: usize, what: &str| -> Result<Vec<f32>, String> {
            let v = constant(node, idx)?;
            if v.len() != want {
                return Err(format!(
                    "{what} has {} values, expected {want} for hidden size {h}",
                    v.len()
                ));
            }
            Ok(v)
        };
    let w = sized(lstm, 1, 4 * h * N_FEATURES, "LSTM W")?;
    let r = sized(lstm, 2, 4 * h * h, "LSTM R")?;
    let b = sized(lstm, 3, 8 * h, "LSTM B")?;
    if let Some(axes) = squeeze.input.get(1).and_then(|n| inits.get(n.as_str())) {
        if axes.int64_data.as_slice() != [0] && axes.raw_data.as_slice() != 0i64.to_le_bytes() {
            return Err("Squeeze axes are not [0]".into());
        }
    }
    for (name, want) in [("alpha", 1.0f32), ("beta", 1.0)] {
        if attr(gemm, name).is_some_and(|a| a.f != want) {
            return Err(format!("Gemm {name} is not {want}"));
        }
    }
    if attr(gemm, "transA").is_some_and(|a| a.i != 0) {
        return Err("Gemm transA is not 0".into());
    }
    // W_out is [H, 1] (or [1, H] with transB = 1): the same H values either way.
    let w_out = sized(gemm, 1, h, "Gemm W_out")?;
    let b_out = sized(gemm, 2, 1, "Gemm bias")?;
    Ok(LstmWeights {
        hidden: h,
        input: N_FEATURES,
        w,
        r,
        b,
        w_out,
        b_out: b_out[0],
    })
}
