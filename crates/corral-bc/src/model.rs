//! The network: a multilayer perceptron in candle on the CPU, its seeded initialisation and its
//! safetensors weights file.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};
use serde::{Deserialize, Serialize};

use crate::BcError;

/// The only activation so far.
pub const RELU: &str = "relu";

/// The shape of the network: `inputs → hidden[0] → … → outputs`, ReLU between layers, a linear
/// last layer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Architecture {
    /// Inputs (the state vector's length).
    pub inputs: usize,
    /// Width of each hidden layer.
    pub hidden: Vec<usize>,
    /// Outputs (free action dimensions, or choices of a discrete action).
    pub outputs: usize,
    /// Activation between layers: `relu`.
    pub activation: String,
}

impl Architecture {
    /// `(inputs, outputs)` of every layer, first to last.
    pub fn layer_sizes(&self) -> Vec<(usize, usize)> {
        let mut sizes = Vec::with_capacity(self.hidden.len() + 1);
        let mut from = self.inputs;
        for &h in &self.hidden {
            sizes.push((from, h));
            from = h;
        }
        sizes.push((from, self.outputs));
        sizes
    }

    /// Number of trainable parameters.
    pub fn parameters(&self) -> usize {
        self.layer_sizes().iter().map(|(i, o)| i * o + o).sum()
    }

    /// Checks sizes and activation.
    pub fn check(&self) -> Result<(), String> {
        if self.activation != RELU {
            return Err(format!(
                "activation {:?} (this version knows {RELU:?})",
                self.activation
            ));
        }
        if self.inputs == 0 || self.outputs == 0 || self.hidden.contains(&0) {
            return Err(format!(
                "a layer of width 0 ({} → {:?} → {})",
                self.inputs, self.hidden, self.outputs
            ));
        }
        if self.parameters() > MAX_PARAMETERS {
            return Err(format!(
                "{} parameters (at most {MAX_PARAMETERS})",
                self.parameters()
            ));
        }
        Ok(())
    }
}

/// Largest network accepted: far above any low-dimensional policy, low enough that a corrupt
/// metadata file cannot make the loader allocate gigabytes.
const MAX_PARAMETERS: usize = 50_000_000;

/// One dense layer: `y = x Wᵀ + b`.
#[derive(Debug)]
struct Layer {
    /// `[outputs, inputs]`.
    weight: Var,
    /// `[outputs]`.
    bias: Var,
}

/// The network (see [`Architecture`]).
#[derive(Debug)]
pub struct Mlp {
    arch: Architecture,
    layers: Vec<Layer>,
}

impl Mlp {
    /// A fresh network, initialised like PyTorch's `nn.Linear` (weights and biases uniform in
    /// `±1/√inputs`) from `seed`.
    pub fn new(arch: &Architecture, seed: u64) -> Result<Self, BcError> {
        arch.check().map_err(BcError::InvalidOption)?;
        let mut rng = crate::rng::stream(seed);
        let mut layers = Vec::new();
        for (inputs, outputs) in arch.layer_sizes() {
            #[allow(clippy::cast_precision_loss)]
            let bound = 1.0 / (inputs as f64).sqrt();
            let mut draw = |n: usize| -> Vec<f32> {
                (0..n).map(|_| rng.uniform(-bound, bound) as f32).collect()
            };
            let weight = Var::from_vec(draw(inputs * outputs), (outputs, inputs), &Device::Cpu)?;
            let bias = Var::from_vec(draw(outputs), outputs, &Device::Cpu)?;
            layers.push(Layer { weight, bias });
        }
        Ok(Mlp {
            arch: arch.clone(),
            layers,
        })
    }

    /// The shape of the network.
    pub fn architecture(&self) -> &Architecture {
        &self.arch
    }

    /// Every trainable variable, for an optimiser.
    pub fn vars(&self) -> Vec<Var> {
        self.layers
            .iter()
            .flat_map(|l| [l.weight.clone(), l.bias.clone()])
            .collect()
    }

    /// Outputs for a batch `x` of shape `[batch, inputs]` (f32).
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len().saturating_sub(1);
        for (i, layer) in self.layers.iter().enumerate() {
            h = h
                .matmul(&layer.weight.as_tensor().t()?)?
                .broadcast_add(layer.bias.as_tensor())?;
            if i < last {
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    /// Outputs for `rows` rows of inputs laid out one after the other.
    pub fn predict(&self, inputs: Vec<f32>, rows: usize) -> Result<Vec<Vec<f32>>, BcError> {
        let x = Tensor::from_vec(inputs, (rows, self.arch.inputs), &Device::Cpu)?;
        Ok(self.forward(&x)?.to_vec2::<f32>()?)
    }

    fn names(i: usize) -> (String, String) {
        (format!("layers.{i}.weight"), format!("layers.{i}.bias"))
    }

    /// Writes the weights as safetensors (`layers.<i>.weight` `[out, in]`, `layers.<i>.bias`
    /// `[out]`, f32) to `path`.
    pub fn save(&self, path: &Path) -> Result<(), BcError> {
        let mut tensors: HashMap<String, Tensor> = HashMap::new();
        for (i, layer) in self.layers.iter().enumerate() {
            let (w, b) = Self::names(i);
            tensors.insert(w, layer.weight.as_tensor().clone());
            tensors.insert(b, layer.bias.as_tensor().clone());
        }
        candle_core::safetensors::save(&tensors, path)?;
        Ok(())
    }

    /// Reads weights written by [`Mlp::save`], checking every tensor's presence, dtype and shape
    /// against `arch`; the error names what is wrong.
    pub fn load(arch: &Architecture, path: &Path) -> Result<Self, BcError> {
        arch.check()
            .map_err(|reason| BcError::bad_policy(path, reason))?;
        let bytes = std::fs::read(path).map_err(|e| BcError::io(path, e))?;
        let mut tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
            .map_err(|e| BcError::bad_policy(path, format!("not a safetensors file: {e}")))?;
        let mut layers = Vec::new();
        for (i, (inputs, outputs)) in arch.layer_sizes().into_iter().enumerate() {
            let (wn, bn) = Self::names(i);
            let mut take = |name: &str, shape: &[usize]| -> Result<Var, BcError> {
                let t = tensors
                    .remove(name)
                    .ok_or_else(|| BcError::bad_policy(path, format!("no tensor {name}")))?;
                if t.dtype() != DType::F32 || t.dims() != shape {
                    return Err(BcError::bad_policy(
                        path,
                        format!(
                            "tensor {name} is {:?} {:?}, expected F32 {shape:?}",
                            t.dtype(),
                            t.dims()
                        ),
                    ));
                }
                let values = t.flatten_all()?.to_vec1::<f32>()?;
                if values.iter().any(|v| !v.is_finite()) {
                    return Err(BcError::bad_policy(
                        path,
                        format!("tensor {name} holds non-finite values"),
                    ));
                }
                Ok(Var::from_tensor(&t)?)
            };
            let weight = take(&wn, &[outputs, inputs])?;
            let bias = take(&bn, &[outputs])?;
            layers.push(Layer { weight, bias });
        }
        if let Some(extra) = tensors.keys().min() {
            return Err(BcError::bad_policy(
                path,
                format!("unexpected tensor {extra} for the architecture in the metadata"),
            ));
        }
        Ok(Mlp {
            arch: arch.clone(),
            layers,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arch() -> Architecture {
        Architecture {
            inputs: 3,
            hidden: vec![8, 4],
            outputs: 2,
            activation: RELU.into(),
        }
    }

    #[test]
    fn initialisation_is_seeded_and_bounded() {
        let a = Mlp::new(&arch(), 1).unwrap();
        let b = Mlp::new(&arch(), 1).unwrap();
        let c = Mlp::new(&arch(), 2).unwrap();
        let x = vec![0.5f32, -1.0, 2.0];
        let ya = a.predict(x.clone(), 1).unwrap();
        assert_eq!(ya, b.predict(x.clone(), 1).unwrap());
        assert_ne!(ya, c.predict(x, 1).unwrap());
        let w = a.layers[0].weight.as_tensor().flatten_all().unwrap();
        let w = w.to_vec1::<f32>().unwrap();
        let bound = 1.0 / 3f32.sqrt();
        assert!(w.iter().all(|v| v.abs() <= bound));
        assert_eq!(arch().parameters(), 3 * 8 + 8 + 8 * 4 + 4 + 4 * 2 + 2);
    }

    #[test]
    fn save_load_round_trip_and_shape_check() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        let a = Mlp::new(&arch(), 5).unwrap();
        a.save(&path).unwrap();
        let b = Mlp::load(&arch(), &path).unwrap();
        let x = vec![0.1f32, 0.2, 0.3, -0.1, -0.2, -0.3];
        assert_eq!(a.predict(x.clone(), 2).unwrap(), b.predict(x, 2).unwrap());
        let mut other = arch();
        other.hidden = vec![8, 5];
        let err = Mlp::load(&other, &path).unwrap_err().to_string();
        assert!(err.contains("layers.1.weight"), "{err}");
        let mut shorter = arch();
        shorter.hidden = vec![8];
        shorter.outputs = 4;
        // Its two layers match the file's first two; the file's third is left over.
        let err = Mlp::load(&shorter, &path).unwrap_err().to_string();
        assert!(err.contains("unexpected tensor layers.2"), "{err}");
        std::fs::write(&path, b"not safetensors").unwrap();
        let err = Mlp::load(&arch(), &path).unwrap_err().to_string();
        assert!(err.contains("not a safetensors file"), "{err}");
    }

    #[test]
    fn bad_architectures_are_refused() {
        let mut a = arch();
        a.activation = "tanh".into();
        assert!(Mlp::new(&a, 0).is_err());
        let mut a = arch();
        a.hidden = vec![0];
        assert!(Mlp::new(&a, 0).is_err());
    }
}
