//! Reading contiguous f32 CPU data out of candle tensors and storages.

use candle_core::backend::BackendStorage;
use candle_core::{bail, CpuStorage, Layout, Result, Storage, StorageRef, Tensor};

/// The contiguous f32 slice a (storage, layout) pair describes.
pub fn cpu_f32<'a>(op: &str, s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
    let v = match s {
        CpuStorage::F32(v) => v,
        other => bail!("{op}: only f32 is supported, got {:?}", other.dtype()),
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => bail!("{op}: the input must be contiguous (layout {l:?})"),
    }
}

/// A read lock on a contiguous f32 CPU tensor's storage.
pub struct F32Guard<'a> {
    guard: StorageRef<'a>,
    start: usize,
    end: usize,
}

impl<'a> F32Guard<'a> {
    pub fn new(op: &str, t: &'a Tensor) -> Result<Self> {
        let (guard, layout) = t.storage_and_layout();
        let (start, end) = match &*guard {
            Storage::Cpu(CpuStorage::F32(_)) => match layout.contiguous_offsets() {
                Some(o) => o,
                None => bail!("{op}: the tensor must be contiguous"),
            },
            Storage::Cpu(c) => bail!("{op}: only f32 is supported, got {:?}", c.dtype()),
            _ => bail!("{op}: only the CPU device is supported"),
        };
        Ok(F32Guard { guard, start, end })
    }

    pub fn slice(&self) -> &[f32] {
        match &*self.guard {
            Storage::Cpu(CpuStorage::F32(v)) => &v[self.start..self.end],
            _ => unreachable!("checked in new"),
        }
    }
}

/// Checks a tensor is f32 on the CPU (before a kernel is applied).
pub fn check_cpu_f32(op: &str, t: &Tensor) -> Result<()> {
    if !t.device().is_cpu() {
        bail!("{op}: only the CPU device is supported, got {:?}", t.device().location());
    }
    if t.dtype() != candle_core::DType::F32 {
        bail!("{op}: only f32 is supported, got {:?}", t.dtype());
    }
    Ok(())
}

/// A new CPU tensor from a vector (no gradient tracking: backward results).
pub fn tensor(v: Vec<f32>, dims: &[usize]) -> Result<Tensor> {
    Tensor::from_vec(v, dims, &candle_core::Device::Cpu)
}
