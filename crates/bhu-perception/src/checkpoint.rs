//! Weights on disk: SafeTensors files with bhu's parameter names (the module paths, e.g.
//! `backbone.stages.0.blocks.1.attn.qkv.weight`), loaded strictly — a missing, unexpected or
//! wrong-shape tensor is an error that names it.
//!
//! Parameter ids: burn keys optimizer state by [`ParamId`], which is random at `init`.
//! [`renumber_params`] gives every parameter the id of its position in the module, so a model
//! rebuilt from its config and loaded from SafeTensors (which stores no ids) matches a saved
//! optimizer state exactly — the basis of `bhu train --resume`.

use std::path::Path;

use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::Tensor;

/// Errors of saving and loading weights.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written, or is not SafeTensors.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The file's tensors do not fit the model.
    #[error("{path}: the weights do not match the model:\n{details}")]
    Mismatch {
        /// The file.
        path: String,
        /// One line per missing, unexpected or wrong-shape tensor.
        details: String,
    },
}

/// Gives every float parameter the id of its index in visit order (0, 1, 2, …).
pub fn renumber_params<M: Module>(module: M) -> M {
    struct Renumber(u64);
    impl ModuleMapper for Renumber {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let (_, value, mapper) = param.consume();
            self.0 += 1;
            Param::from_mapped_value(ParamId::from(self.0 - 1), value, mapper)
        }
    }
    module.map(&mut Renumber(0))
}

/// Writes the module's parameters to a SafeTensors file (overwriting it).
pub fn save_safetensors<M: Module>(module: &M, path: &Path) -> Result<(), CheckpointError> {
    let mut store = SafetensorsStore::from_file(path.to_path_buf()).overwrite(true);
    module
        .save_into(&mut store)
        .map_err(|e| CheckpointError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })
}

/// Loads a SafeTensors file into the module. Every parameter of the module must be present
/// with its shape, and the file must hold nothing else.
pub fn load_safetensors<M: Module>(module: &mut M, path: &Path) -> Result<(), CheckpointError> {
    let p = path.display().to_string();
    if !path.is_file() {
        return Err(CheckpointError::Io {
            path: p,
            message: "no such file".into(),
        });
    }
    let mut store = SafetensorsStore::from_file(path.to_path_buf())
        .validate(false)
        .allow_partial(true);
    let result = module
        .load_from(&mut store)
        .map_err(|e| CheckpointError::Io {
            path: p.clone(),
            message: e.to_string(),
        })?;
    let mut lines = Vec::new();
    for (name, _) in &result.missing {
        lines.push(format!("  missing: {name}"));
    }
    for name in &result.unused {
        lines.push(format!("  unexpected: {name}"));
    }
    for e in &result.errors {
        lines.push(format!("  {e}"));
    }
    if lines.is_empty() {
        Ok(())
    } else {
        lines.sort();
        Err(CheckpointError::Mismatch {
            path: p,
            details: lines.join("\n"),
        })
    }
}
