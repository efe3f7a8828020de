//! The inference engines behind [`iart_model::Policy`]: the native engine (the trainer's LSTM kernels on
//! the file's weights, checked against tract at load), tract (pure Rust, the reference), and ONNX Runtime
//! through the `ort` cargo feature. [`load_policy`] picks one by [`Backend`]; the file format itself is
//! `iart-model`'s.

use std::path::Path;
use std::sync::Arc;

use iart_model::{read_file, Backend, ModelError, Policy};

mod native_backend;
mod tract_backend;

#[cfg(feature = "ort")]
mod ort_backend;

pub use self::native_backend::{
    agreement, Agreement, NativePolicy, NativeStream, CHECK_WINDOWS, NATIVE_CHUNK, NATIVE_TOLERANCE,
};
pub use self::tract_backend::{TractPolicy, PAD_CROSSOVER, TRACT_BATCH_SIZES};

#[cfg(feature = "ort")]
pub use self::ort_backend::{load_ort_policy, OrtPolicy, ORT_BATCH, ORT_DYLIB_ENV};

/// Loads and validates `path`, and builds the backend's execution plans once.
pub fn load_policy(path: &Path, backend: Backend) -> Result<Arc<dyn Policy>, ModelError> {
    load_policy_bytes(path, &read_file(path)?, backend)
}

/// As [`load_policy`] for the bytes of an ONNX file (the model embedded in the binary); `path` names it in
/// messages and in the model id.
pub fn load_policy_bytes(
    path: &Path,
    bytes: &[u8],
    backend: Backend,
) -> Result<Arc<dyn Policy>, ModelError> {
    match backend {
        Backend::Native => {
            let reference = TractPolicy::from_bytes(path, bytes)?;
            let native = NativePolicy::from_bytes(path, bytes, iart_core::kernels::kernel())?;
            match native.checked(&reference) {
                Ok(_) => Ok(Arc::new(native)),
                Err(e) => {
                    tracing::warn!("{e}; serving it on tract instead");
                    Ok(Arc::new(reference))
                }
            }
        }
        Backend::Tract => Ok(Arc::new(TractPolicy::from_bytes(path, bytes)?)),
        #[cfg(feature = "ort")]
        Backend::Ort => Ok(Arc::new(OrtPolicy::from_bytes(path, bytes)?)),
        #[cfg(not(feature = "ort"))]
        Backend::Ort => Err(ModelError::OrtNotCompiled {
            path: path.to_path_buf(),
        }),
    }
}

#[cfg(test)]
mod tests;
