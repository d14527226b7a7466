//! Creating a lifter: seeded random initialisation, and loading and saving safetensors weights.
//!
//! candle's own CPU random source cannot be seeded, so initial values come from our generator,
//! one independent stream per parameter name: the same seed gives the same weights whatever the
//! order in which parameters are created.

use crate::{Config, Lifter, ModelError, Result};
use candle_core::{DType, Device, Shape, Tensor};
use candle_nn::{Init, VarBuilder};
use potr3d_core::rng::{name_hash, Rng};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Mutex;

/// safetensors metadata keys of a weights file.
pub const META_CONFIG: &str = "potr3d.config";
pub const META_FORMAT: &str = "potr3d.weights_format";
pub const WEIGHTS_FORMAT_VERSION: &str = "1";

/// A candle var-builder backend that creates every requested tensor from `seed`.
pub struct SeededInit {
    seed: u64,
    made: Mutex<HashMap<String, Tensor>>,
}

impl SeededInit {
    pub fn new(seed: u64) -> Self {
        SeededInit { seed, made: Mutex::new(HashMap::new()) }
    }
}

impl candle_nn::var_builder::SimpleBackend for SeededInit {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        let mut made = self.made.lock().expect("init lock");
        if let Some(t) = made.get(name) {
            return Ok(t.clone());
        }
        let mut rng = Rng::stream(self.seed, name_hash(name));
        let n = s.elem_count();
        let fan_in = s.dims().last().copied().unwrap_or(1).max(1) as f64;
        let v: Vec<f32> = match h {
            Init::Const(c) => vec![c as f32; n],
            Init::Randn { mean, stdev } => (0..n).map(|_| (mean + stdev * rng.normal().clamp(-2.0, 2.0)) as f32).collect(),
            Init::Uniform { lo, up } => (0..n).map(|_| rng.range(lo, up) as f32).collect(),
            Init::Kaiming { .. } => {
                let bound = (1.0 / fan_in).sqrt();
                (0..n).map(|_| rng.range(-bound, bound) as f32).collect()
            }
        };
        let t = Tensor::from_vec(v, s, dev)?.to_dtype(dtype)?;
        made.insert(name.to_string(), t.clone());
        Ok(t)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> candle_core::Result<Tensor> {
        candle_core::bail!("seeded init cannot create {name} without a shape")
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.made.lock().expect("init lock").contains_key(name)
    }
}

impl Lifter {
    /// A lifter with seeded random weights.
    pub fn random(cfg: &Config, seed: u64, device: &Device) -> Result<Self> {
        let vb = VarBuilder::from_backend(Box::new(SeededInit::new(seed)), DType::F32, device.clone());
        Lifter::new(cfg, vb)
    }

    /// A lifter from named tensors; every tensor must be used and none may be missing.
    pub fn from_tensors(cfg: &Config, tensors: HashMap<String, Tensor>, device: &Device) -> Result<Self> {
        let names: std::collections::BTreeSet<String> = tensors.keys().cloned().collect();
        let lifter = Lifter::new(cfg, VarBuilder::from_tensors(tensors, DType::F32, device))?;
        let used: std::collections::BTreeSet<String> = lifter.params().iter().map(|p| p.name.clone()).collect();
        let extra: Vec<&String> = names.difference(&used).collect();
        if !extra.is_empty() {
            return Err(ModelError::Config(format!("weights hold tensors the config does not use: {extra:?}")));
        }
        Ok(lifter)
    }

    /// Loads weights written by [`Lifter::save`]. The config stored in the file must match `cfg`
    /// when both are given; with `cfg` `None` the stored one is used.
    pub fn load(path: &Path, cfg: Option<&Config>, device: &Device) -> Result<Self> {
        let file_err = |problem: String| ModelError::File { path: path.display().to_string(), problem };
        let bytes = std::fs::read(path).map_err(|e| file_err(format!("cannot read weights: {e}")))?;
        let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| file_err(format!("not a safetensors file: {e}")))?;
        let stored = match meta.metadata().as_ref().and_then(|m| m.get(META_CONFIG)) {
            Some(json) => Some(Config::from_json(json).map_err(|e| file_err(format!("stored config: {e}")))?),
            None => None,
        };
        let cfg = match (cfg, stored) {
            (Some(c), Some(s)) if *c != s => {
                return Err(file_err(format!(
                    "the weights were made for config {} but config {} was given",
                    serde_json::to_string(&s).unwrap_or_default(),
                    serde_json::to_string(c).unwrap_or_default()
                )))
            }
            (Some(c), _) => c.clone(),
            (None, Some(s)) => s,
            (None, None) => return Err(file_err("the file stores no config; pass one".into())),
        };
        let tensors = candle_core::safetensors::load_buffer(&bytes, device).map_err(|e| file_err(format!("cannot read tensors: {e}")))?;
        Lifter::from_tensors(&cfg, tensors, device).map_err(|e| file_err(e.to_string()))
    }

    /// Saves the weights (and the config, as metadata) atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let tensors = self.tensors();
        let mut meta = HashMap::new();
        meta.insert(META_CONFIG.to_string(), serde_json::to_string(&self.cfg).expect("config serialises"));
        meta.insert(META_FORMAT.to_string(), WEIGHTS_FORMAT_VERSION.to_string());
        let mut sorted: Vec<(String, Tensor)> = tensors.into_iter().collect();
        sorted.sort_by(|a, b| a.0.cmp(&b.0));
        let bytes = safetensors::serialize(sorted.iter().map(|(k, v)| (k.as_str(), v)), Some(meta))
            .map_err(|e| ModelError::File { path: path.display().to_string(), problem: format!("cannot serialise: {e}") })?;
        potr3d_core::formats::write_atomic(path, &bytes)
            .map_err(|e| ModelError::File { path: path.display().to_string(), problem: format!("cannot write: {e}") })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> Config {
        Config { dim: 16, heads: 2, layers: 1, t_max: 5, ..Config::default() }
    }

    #[test]
    fn seeded_init_is_deterministic_and_seed_dependent() {
        let dev = Device::Cpu;
        let a = Lifter::random(&tiny(), 3, &dev).unwrap();
        let b = Lifter::random(&tiny(), 3, &dev).unwrap();
        let c = Lifter::random(&tiny(), 4, &dev).unwrap();
        let flat =
            |l: &Lifter| -> Vec<f32> { l.params().iter().flat_map(|p| p.value.flatten_all().unwrap().to_vec1::<f32>().unwrap()).collect() };
        assert_eq!(flat(&a), flat(&b));
        assert_ne!(flat(&a), flat(&c));
    }

    #[test]
    fn save_load_round_trip_and_config_mismatch() {
        let dev = Device::Cpu;
        let dir = std::env::temp_dir().join(format!("potr3d-model-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("w.safetensors");
        let a = Lifter::random(&tiny(), 3, &dev).unwrap();
        a.save(&p).unwrap();
        let b = Lifter::load(&p, None, &dev).unwrap();
        assert_eq!(b.cfg, a.cfg);
        for (x, y) in a.params().iter().zip(b.params()) {
            assert_eq!(x.name, y.name);
            assert_eq!(x.value.flatten_all().unwrap().to_vec1::<f32>().unwrap(), y.value.flatten_all().unwrap().to_vec1::<f32>().unwrap());
        }
        let other = Config { dim: 32, ..tiny() };
        let e = Lifter::load(&p, Some(&other), &dev).unwrap_err().to_string();
        assert!(e.contains("were made for config"), "{e}");
        // A truncated file is refused with the path named.
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let e = Lifter::load(&p, None, &dev).unwrap_err().to_string();
        assert!(e.contains("w.safetensors"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
