//! The tract backend: validates the file, then builds one optimised, runnable plan per fixed batch
//! size in [`TRACT_BATCH_SIZES`] at load time (tract needs the batch fixed before
//! `into_optimized`), and answers `predict` by running full batches of 64 and either single-window
//! plans or one zero-padded batch for the remainder, whichever is cheaper.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tract_onnx::prelude::*;

use iart_model::{
    self as model, policy_id, window_count, Backend, ModelError, ModelMeta, Policy, N_FEATURES,
};

/// The batch sizes tract plans are built for, smallest first.
pub const TRACT_BATCH_SIZES: [usize; 2] = [1, 64];

/// Remainders of at most this many windows run through the batch-1 plan one by one; larger ones
/// are zero-padded into one batch-64 run. From `cargo bench -p iart-infer --bench inference` (H = 100): one
/// batch-64 run costs about as much as 31 batch-1 runs (8.2 ms vs 0.26 ms).
pub const PAD_CROSSOVER: usize = 31;

type Plan = Arc<TypedRunnableModel>;

/// A model loaded into tract, shared (read-only) by every session.
pub struct TractPolicy {
    /// The file, for error messages.
    path: PathBuf,
    /// `<stem>@<sha256 prefix>`.
    id: String,
    /// Parsed and validated metadata.
    meta: ModelMeta,
    /// Plan for one window.
    single: Plan,
    /// Plan for [`TRACT_BATCH_SIZES`]`[1]` windows.
    batch: Plan,
}

impl std::fmt::Debug for TractPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TractPolicy")
            .field("path", &self.path)
            .field("id", &self.id)
            .finish_non_exhaustive()
    }
}

impl TractPolicy {
    /// Reads, validates and plans `path`.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        Self::from_bytes(path, &model::read_file(path)?)
    }

    /// Validates and plans the ONNX file `bytes`; `path` names it in messages and in the model id.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, ModelError> {
        let (_, meta, _) = model::parse(path, bytes)?;
        let backend_err = |e: TractError| ModelError::Backend {
            path: path.to_path_buf(),
            backend: Backend::Tract,
            message: format!("{e:#}"),
        };
        let framework = tract_onnx::onnx();
        let proto = framework
            .proto_model_for_read(&mut &bytes[..])
            .map_err(backend_err)?;
        let plan = |batch: usize| -> TractResult<Plan> {
            let mut model = framework.model_for_proto_model(&proto)?;
            // The file's output fact carries the symbolic batch; let tract infer it from the input.
            model.set_output_fact(0, InferenceFact::default())?;
            model
                .with_input_fact(0, f32::fact([batch, meta.window, N_FEATURES]).into())?
                .into_optimized()?
                .into_runnable()
        };
        let single = plan(TRACT_BATCH_SIZES[0]).map_err(backend_err)?;
        let batch = plan(TRACT_BATCH_SIZES[1]).map_err(backend_err)?;
        Ok(TractPolicy {
            path: path.to_path_buf(),
            id: policy_id(path, bytes),
            meta,
            single,
            batch,
        })
    }

    /// Runs `plan` (built for `batch` windows) on exactly `batch` windows.
    fn run(
        &self,
        plan: &Plan,
        batch: usize,
        data: &[f32],
        out: &mut Vec<f32>,
        keep: usize,
    ) -> Result<(), ModelError> {
        let err = |e: TractError| ModelError::Backend {
            path: self.path.clone(),
            backend: Backend::Tract,
            message: format!("{e:#}"),
        };
        let input =
            Tensor::from_shape(&[batch, self.meta.window, N_FEATURES], data).map_err(err)?;
        let result = plan.run(tvec!(input.into())).map_err(err)?;
        let probs = result[0].to_plain_array_view::<f32>().map_err(err)?;
        if probs.len() != batch {
            return Err(ModelError::Backend {
                path: self.path.clone(),
                backend: Backend::Tract,
                message: format!("output has {} values for a batch of {batch}", probs.len()),
            });
        }
        out.extend(probs.iter().take(keep).copied());
        Ok(())
    }
}

impl Policy for TractPolicy {
    fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    fn id(&self) -> &str {
        &self.id
    }

    fn backend(&self) -> Backend {
        Backend::Tract
    }

    fn predict(&self, windows: &[f32]) -> Result<Vec<f32>, ModelError> {
        let n = window_count(&self.path, &self.meta, windows)?;
        let window_len = self.meta.window_len();
        let big = TRACT_BATCH_SIZES[1];
        let mut out = Vec::with_capacity(n);
        for chunk in windows.chunks(big * window_len) {
            let k = chunk.len() / window_len;
            if k == big {
                self.run(&self.batch, big, chunk, &mut out, big)?;
            } else if k <= PAD_CROSSOVER {
                for one in chunk.chunks_exact(window_len) {
                    self.run(&self.single, 1, one, &mut out, 1)?;
                }
            } else {
                let mut padded = vec![0.0f32; big * window_len];
                padded[..chunk.len()].copy_from_slice(chunk);
                self.run(&self.batch, big, &padded, &mut out, k)?;
            }
        }
        Ok(out)
    }
}
