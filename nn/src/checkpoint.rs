//! Loading safetensors weights into a network, checked: every tensor the network expects
//! must be there with its shape, and nothing else; a mismatch says what was expected and
//! what was found.

use candle_core::{Device, Tensor, Var};

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint {dir}: {message}")]
    Invalid { dir: String, message: String },
    #[error("checkpoint {dir}: tensor '{name}' has shape {found:?}, the {method} network expects {expected:?}")]
    Shape { dir: String, name: String, method: String, expected: Vec<usize>, found: Vec<usize> },
    #[error("checkpoint {dir}: the {method} network expects tensor '{name}', which the file lacks (is it a checkpoint of another method?)")]
    Missing { dir: String, name: String, method: String },
    #[error("checkpoint {dir}: tensor '{name}' is not part of the {method} network (is it a checkpoint of another method?)")]
    Unexpected { dir: String, name: String, method: String },
}

pub fn invalid(dir: &std::path::Path, m: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Invalid { dir: dir.display().to_string(), message: m.to_string() }
}

/// Loads `dir/file` and returns its tensors in the order of `vars`, checking names and shapes
/// against them; `network` names the architecture in the errors.
pub fn load_checked(dir: &std::path::Path, file: &str, network: &str, vars: &[(String, Var)], dev: &Device) -> Result<Vec<Tensor>, CheckpointError> {
    let p = dir.join(file);
    let mut tensors = candle_core::safetensors::load(&p, dev).map_err(|e| invalid(dir, format!("{file}: {e}")))?;
    let d = dir.display().to_string();
    let mut out = Vec::with_capacity(vars.len());
    for (name, var) in vars {
        let t = tensors.remove(name).ok_or_else(|| CheckpointError::Missing { dir: d.clone(), name: name.clone(), method: network.into() })?;
        if t.dims() != var.dims() {
            return Err(CheckpointError::Shape { dir: d, name: name.clone(), method: network.into(), expected: var.dims().to_vec(), found: t.dims().to_vec() });
        }
        out.push(t);
    }
    if let Some(name) = tensors.keys().min() {
        return Err(CheckpointError::Unexpected { dir: d, name: name.clone(), method: network.into() });
    }
    Ok(out)
}
