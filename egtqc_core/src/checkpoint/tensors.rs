//! Named tensors in and out of a safetensors file, for the parts of a checkpoint that own
//! them (the learner, the replay buffers, the observation statistics): a [`TensorWriter`]
//! collects a part's entries by name, a [`TensorReader`] hands them back typed, with the
//! dtype and shape the reader asks for checked, so no part parses bytes itself and no
//! decoder trusts a stored shape (the fuzz targets' rule: nothing is allocated that the
//! file's own bytes do not already hold).

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use super::error::CheckpointError;
use crate::naming::NamedRange;

/// One tensor to write: name, dtype, shape, little-endian bytes.
type Entry = (String, Dtype, Vec<usize>, Vec<u8>);

/// The tensors of one file, in the order the parts add them.
#[derive(Default)]
pub(crate) struct TensorWriter {
    entries: Vec<Entry>,
}

fn le_bytes<T: Copy, const N: usize>(v: &[T], to_le: fn(T) -> [u8; N]) -> Vec<u8> {
    v.iter().flat_map(|&x| to_le(x)).collect()
}

impl TensorWriter {
    /// An F32 tensor.
    pub(crate) fn f32s(&mut self, name: impl Into<String>, shape: Vec<usize>, v: &[f32]) {
        let bytes = le_bytes(v, f32::to_le_bytes);
        self.entries.push((name.into(), Dtype::F32, shape, bytes));
    }

    /// An F64 tensor.
    pub(crate) fn f64s(&mut self, name: impl Into<String>, shape: Vec<usize>, v: &[f64]) {
        let bytes = le_bytes(v, f64::to_le_bytes);
        self.entries.push((name.into(), Dtype::F64, shape, bytes));
    }

    /// A U64 tensor.
    pub(crate) fn u64s(&mut self, name: impl Into<String>, shape: Vec<usize>, v: &[u64]) {
        let bytes = le_bytes(v, u64::to_le_bytes);
        self.entries.push((name.into(), Dtype::U64, shape, bytes));
    }

    /// A U32 tensor.
    pub(crate) fn u32s(&mut self, name: impl Into<String>, shape: Vec<usize>, v: &[u32]) {
        let bytes = le_bytes(v, u32::to_le_bytes);
        self.entries.push((name.into(), Dtype::U32, shape, bytes));
    }

    /// The F32 tensors `names` cuts out of the flat buffer `flat` (a network's parameters).
    pub(crate) fn flat(&mut self, names: &[NamedRange], flat: &[f32]) {
        for t in names {
            self.f32s(t.name.clone(), t.shape.clone(), &flat[t.range.clone()]);
        }
    }

    /// The safetensors bytes of the file `path` (named in errors), with the header's
    /// `format: egtqc-checkpoint`.
    pub(super) fn serialize(&self, path: &Path) -> Result<Vec<u8>, CheckpointError> {
        let tensor_err = |e: safetensors::SafeTensorError| CheckpointError::Tensors {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let views = self
            .entries
            .iter()
            .map(|(name, dtype, shape, bytes)| {
                TensorView::new(*dtype, shape.clone(), bytes)
                    .map(|v| (name.clone(), v))
                    .map_err(tensor_err)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let info = HashMap::from([("format".to_string(), "egtqc-checkpoint".to_string())]);
        safetensors::serialize(views, Some(info)).map_err(tensor_err)
    }
}

/// The tensors of one parsed file, by name; every getter names the file in its errors.
pub(crate) struct TensorReader<'a> {
    path: &'a Path,
    tensors: SafeTensors<'a>,
}

impl<'a> TensorReader<'a> {
    /// Parses the safetensors `bytes` of `path`.
    pub(super) fn parse(path: &'a Path, bytes: &'a [u8]) -> Result<Self, CheckpointError> {
        let tensors = SafeTensors::deserialize(bytes).map_err(|e| CheckpointError::Tensors {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Ok(Self { path, tensors })
    }

    /// The file, for the parts' own errors about what it holds.
    pub(crate) fn path(&self) -> &Path {
        self.path
    }

    fn raw(&self, name: &str, dtype: Dtype, shape: &[usize]) -> Result<&[u8], CheckpointError> {
        Ok(self.raw_of(name, &[dtype], shape)?.1)
    }

    /// A tensor of `shape` stored as any of `dtypes`, with the one it has.
    fn raw_of(
        &self,
        name: &str,
        dtypes: &[Dtype],
        shape: &[usize],
    ) -> Result<(Dtype, &[u8]), CheckpointError> {
        let t = self
            .tensors
            .tensor(name)
            .map_err(|_| CheckpointError::MissingTensor {
                path: self.path.to_path_buf(),
                name: name.to_string(),
            })?;
        if !dtypes.contains(&t.dtype()) || t.shape() != shape {
            let names: Vec<String> = dtypes.iter().map(|d| format!("{d:?}")).collect();
            return Err(CheckpointError::Mismatch {
                path: self.path.to_path_buf(),
                name: name.to_string(),
                found: format!("{:?} {:?}", t.dtype(), t.shape()),
                expected: format!("{} {shape:?}", names.join(" or ")),
            });
        }
        Ok((t.dtype(), t.data()))
    }

    /// An F32 tensor of `shape`.
    pub(crate) fn f32s(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, CheckpointError> {
        let data = self.raw(name, Dtype::F32, shape)?;
        Ok(data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
            .collect())
    }

    /// A one-dimensional F64 tensor of any length.
    pub(crate) fn f64_vector(&self, name: &str) -> Result<Vec<f64>, CheckpointError> {
        let len = match self.tensors.tensor(name) {
            Ok(t) if t.shape().len() == 1 => t.shape()[0],
            _ => 0,
        };
        let data = self.raw(name, Dtype::F64, &[len])?;
        Ok(data
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
            .collect())
    }

    /// An F64 tensor of shape `[1]`.
    pub(crate) fn f64_scalar(&self, name: &str) -> Result<f64, CheckpointError> {
        let data = self.raw(name, Dtype::F64, &[1])?;
        Ok(f64::from_le_bytes(data.try_into().expect("8 bytes")))
    }

    /// The flat buffer of `len` values that the F32 tensors `names` cut up (the inverse of
    /// [`TensorWriter::flat`]).
    pub(crate) fn flat(
        &self,
        names: &[NamedRange],
        len: usize,
    ) -> Result<Vec<f32>, CheckpointError> {
        let mut out = vec![0.0; len];
        for t in names {
            out[t.range.clone()].copy_from_slice(&self.f32s(&t.name, &t.shape)?);
        }
        Ok(out)
    }

    /// A U64 column of `rows` values (F64 in checkpoints written before, see
    /// [`TensorReader::integers`]).
    pub(crate) fn u64s(&self, name: &str, rows: usize) -> Result<Vec<u64>, CheckpointError> {
        self.integers(name, Dtype::U64, rows)
    }

    /// A U32 column of `rows` values (F64 in checkpoints written before).
    pub(crate) fn u32s(&self, name: &str, rows: usize) -> Result<Vec<u32>, CheckpointError> {
        self.integers(name, Dtype::U32, rows)
    }

    /// An integer column of `rows` values stored as `dtype` now and as F64 in checkpoints
    /// written before integers were; an F64 that is not an integer of the type is refused.
    fn integers<T: TryFrom<u64>>(
        &self,
        name: &str,
        dtype: Dtype,
        rows: usize,
    ) -> Result<Vec<T>, CheckpointError> {
        let (found, data) = self.raw_of(name, &[dtype, Dtype::F64], &[rows])?;
        let bad = || CheckpointError::Tensors {
            path: self.path.to_path_buf(),
            message: format!("tensor {name} holds a value that is not a {dtype:?} integer"),
        };
        let width = data.len() / rows.max(1);
        data.chunks_exact(width.max(1))
            .map(|b| {
                let x = match found {
                    Dtype::F64 => {
                        let f = f64::from_le_bytes(b.try_into().expect("8 bytes"));
                        let exact = f >= 0.0 && f.fract() == 0.0 && f < u64::MAX as f64;
                        exact.then_some(f as u64).ok_or_else(bad)?
                    }
                    Dtype::U32 => u32::from_le_bytes(b.try_into().expect("4 bytes")).into(),
                    _ => u64::from_le_bytes(b.try_into().expect("8 bytes")),
                };
                T::try_from(x).map_err(|_| bad())
            })
            .collect()
    }
}

/// Buffers of `rows` rows the sidecar asks for must be ones the allocator can grant: probed
/// with a fallible reservation (freed at once; the buffers' zeroed pages are only mapped as
/// they are used), so an absurd `buffer_size` or `batch_size` is an error rather than an
/// overflow or an abort. `sidecar` is the file that asked.
pub(crate) fn check_capacity(
    rows: usize,
    row_bytes: usize,
    what: &str,
    sidecar: &Path,
) -> Result<(), CheckpointError> {
    let bytes = rows
        .checked_mul(row_bytes)
        .filter(|&b| b <= isize::MAX as usize);
    match bytes {
        Some(b) if Vec::<u8>::new().try_reserve_exact(b).is_ok() => Ok(()),
        _ => Err(CheckpointError::Meta {
            path: sidecar.to_path_buf(),
            message: format!("a {what} of {rows} rows cannot be allocated"),
        }),
    }
}
