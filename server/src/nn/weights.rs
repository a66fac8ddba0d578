//! Named f32 tensors to and from safetensors bytes.
//!
//! This is the one format for everything that leaves the learner: policy
//! updates to workers, checkpoints on disk. Any of them loads in PyTorch with
//! `safetensors.torch.load_file`.

use super::checkpoint_error::CheckpointError;
use std::borrow::Cow;
use std::collections::HashMap;
use tch::{Kind, Tensor};

#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("safetensors: {0}")]
    Format(#[from] safetensors::SafeTensorError),
    #[error("tensor `{0}` is not float32")]
    NotF32(String),
    #[error("tensor `{name}`: {source}")]
    Tensor { name: String, source: tch::TchError },
}

struct F32View {
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl safetensors::View for &F32View {
    fn dtype(&self) -> safetensors::Dtype {
        safetensors::Dtype::F32
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// Serialises tensors (copied to CPU f32) with optional string metadata.
pub fn to_safetensors(tensors: &[(String, Tensor)], metadata: Option<HashMap<String, String>>) -> Result<Vec<u8>, WeightsError> {
    let views = tensors
        .iter()
        .map(|(name, t)| {
            let flat = t.detach().to_device(tch::Device::Cpu).to_kind(Kind::Float).flatten(0, -1);
            let values = Vec::<f32>::try_from(&flat).map_err(|source| WeightsError::Tensor { name: name.clone(), source })?;
            let shape = t.size().iter().map(|&d| d as usize).collect();
            Ok((name.clone(), F32View { shape, bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect() }))
        })
        .collect::<Result<Vec<_>, WeightsError>>()?;
    Ok(safetensors::serialize(views.iter().map(|(n, v)| (n.as_str(), v)), metadata)?)
}

/// The tensors of a safetensors file on disk; an error names the file.
pub fn read_safetensors(path: &std::path::Path) -> Result<HashMap<String, Tensor>, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|e| CheckpointError::file(path, e))?;
    from_safetensors(&bytes).map_err(|e| CheckpointError::file(path, e))
}

/// Parses safetensors bytes into CPU f32 tensors, keyed by name.
pub fn from_safetensors(bytes: &[u8]) -> Result<HashMap<String, Tensor>, WeightsError> {
    let st = safetensors::SafeTensors::deserialize(bytes)?;
    st.tensors()
        .into_iter()
        .map(|(name, view)| {
            if view.dtype() != safetensors::Dtype::F32 {
                return Err(WeightsError::NotF32(name));
            }
            let values: Vec<f32> = view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            let shape: Vec<i64> = view.shape().iter().map(|&d| d as i64).collect();
            Ok((name, Tensor::from_slice(&values).view(shape.as_slice())))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_names_shapes_and_values() {
        let w = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0]).view([2, 3]);
        let b = Tensor::from_slice(&[-0.5f32]);
        let bytes = to_safetensors(&[("fc1.weight".into(), w), ("fc1.bias".into(), b)], None).unwrap();
        let back = from_safetensors(&bytes).unwrap();
        assert_eq!(back["fc1.weight"].size(), [2, 3]);
        assert_eq!(Vec::<f32>::try_from(back["fc1.weight"].flatten(0, -1)).unwrap(), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(Vec::<f32>::try_from(&back["fc1.bias"]).unwrap(), [-0.5]);
    }

    #[test]
    fn refuses_garbage() {
        let err = from_safetensors(b"not a safetensors file").unwrap_err();
        assert!(err.to_string().starts_with("safetensors:"), "{err}");
    }
}
