//! safetensors files of named f32 tensors, written atomically.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::RlError;

/// Named f32 tensors in PyTorch layout: name → (shape, row-major values).
pub type NamedTensors = BTreeMap<String, (Vec<usize>, Vec<f32>)>;

fn io_err(path: &Path, source: std::io::Error) -> RlError {
    RlError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Serialises named tensors (with string metadata) to safetensors bytes.
pub fn to_bytes(
    tensors: &NamedTensors,
    metadata: Option<HashMap<String, String>>,
) -> Result<Vec<u8>, RlError> {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(n, (s, v))| {
            let b = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            (n.clone(), s.clone(), b)
        })
        .collect();
    let mut views = Vec::with_capacity(bytes.len());
    for (n, s, b) in &bytes {
        let v = TensorView::new(Dtype::F32, s.clone(), b)
            .map_err(|e| RlError::Format(e.to_string()))?;
        views.push((n.clone(), v));
    }
    safetensors::serialize(views, metadata).map_err(|e| RlError::Format(e.to_string()))
}

/// Parses safetensors bytes of f32 tensors; returns them and the metadata.
pub fn from_bytes(bytes: &[u8]) -> Result<(NamedTensors, HashMap<String, String>), RlError> {
    let (_, meta) =
        SafeTensors::read_metadata(bytes).map_err(|e| RlError::Format(e.to_string()))?;
    let st = SafeTensors::deserialize(bytes).map_err(|e| RlError::Format(e.to_string()))?;
    let mut out = NamedTensors::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(RlError::Tensor {
                name,
                why: format!("dtype {:?}, expected F32", view.dtype()),
            });
        }
        let data = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        out.insert(name, (view.shape().to_vec(), data));
    }
    Ok((out, meta.metadata().clone().unwrap_or_default()))
}

/// Writes `bytes` to `path` through a temporary file and a rename, so a
/// reader never sees a torn file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), RlError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(|e| io_err(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io_err(path, e))
}

/// Reads a safetensors file.
pub fn read(path: &Path) -> Result<(NamedTensors, HashMap<String, String>), RlError> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    from_bytes(&bytes)
}

/// Writes a safetensors file atomically.
pub fn write(
    path: &Path,
    tensors: &NamedTensors,
    metadata: Option<HashMap<String, String>>,
) -> Result<(), RlError> {
    write_atomic(path, &to_bytes(tensors, metadata)?)
}

/// Tensor `name` of `t`, checked to have `shape` (and, with `finite`, only
/// finite values): a typed error naming the tensor otherwise.
pub(crate) fn tensor(
    t: &NamedTensors,
    name: String,
    shape: Vec<usize>,
    finite: bool,
) -> Result<Vec<f32>, RlError> {
    let (s, d) = t.get(&name).ok_or_else(|| RlError::Tensor {
        name: name.clone(),
        why: "missing".into(),
    })?;
    if *s != shape {
        return Err(RlError::Tensor {
            name,
            why: format!("shape {s:?}, expected {shape:?}"),
        });
    }
    if finite && d.iter().any(|v| !v.is_finite()) {
        return Err(RlError::Tensor {
            name,
            why: "non-finite values".into(),
        });
    }
    Ok(d.clone())
}
