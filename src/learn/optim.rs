//! AdamW with saveable state.
//!
//! candle-nn's `AdamW` keeps its moments private, so a resumed run would restart them from zero and
//! take a few hundred noisy steps; this one exposes them for [`super::save_checkpoint`].

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

/// Hyperparameters of [`AdamW`] (defaults: lr 1e-3, betas 0.9 / 0.999, eps 1e-8, no weight decay, no clipping).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamWParams {
    /// Learning rate (step size of each update).
    pub lr: f64,
    /// Decay rate of the first-moment (gradient mean) estimate.
    pub beta1: f64,
    /// Decay rate of the second-moment (squared gradient) estimate.
    pub beta2: f64,
    /// Added to the square root of the second moment to keep the division finite.
    pub eps: f64,
    /// Decoupled weight decay: each step multiplies every variable by `1 - lr * weight_decay`.
    pub weight_decay: f64,
    /// Gradients are scaled down together when their global norm exceeds this.
    pub max_grad_norm: Option<f64>,
}

impl Default for AdamWParams {
    fn default() -> Self {
        Self { lr: 1e-3, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0, max_grad_norm: None }
    }
}

struct Slot {
    name: String,
    var: Var,
    first_moment: Tensor,
    second_moment: Tensor,
}

/// AdamW over every float variable of a [`VarMap`] (in name order, so state files are stable).
pub struct AdamW {
    params: AdamWParams,
    step: u64,
    slots: Vec<Slot>,
}

impl std::fmt::Debug for AdamW {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AdamW")
            .field("params", &self.params)
            .field("step", &self.step)
            .field("vars", &self.slots.len())
            .finish()
    }
}

impl AdamW {
    /// An optimizer over the float variables of `varmap` (others are skipped), its moments at zero.
    pub fn new(varmap: &VarMap, params: AdamWParams) -> Result<Self> {
        let data = varmap.data().lock().map_err(|_| candle_core::Error::Msg("VarMap lock poisoned".into()))?;
        let mut names: Vec<&String> = data.keys().collect();
        names.sort();
        let mut slots = Vec::with_capacity(names.len());
        for name in names {
            let var = data[name].clone();
            if !var.dtype().is_float() {
                continue;
            }
            let first_moment = var.as_tensor().zeros_like()?;
            let second_moment = var.as_tensor().zeros_like()?;
            slots.push(Slot { name: name.clone(), var, first_moment, second_moment });
        }
        Ok(Self { params, step: 0, slots })
    }

    /// The current hyperparameters.
    pub fn params(&self) -> &AdamWParams {
        &self.params
    }

    /// The current learning rate.
    pub fn learning_rate(&self) -> f64 {
        self.params.lr
    }

    /// Sets the learning rate for the next steps (for a schedule); the moments are kept.
    pub fn set_learning_rate(&mut self, lr: f64) {
        self.params.lr = lr;
    }

    /// Optimizer steps taken (the bias correction depends on it).
    pub fn steps_taken(&self) -> u64 {
        self.step
    }

    /// `loss.backward()` then [`step`](Self::step); returns the gradient norm before clipping.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<f64> {
        let grads = loss.backward()?;
        self.step(&grads)
    }

    /// One update; returns the global gradient norm (before clipping).
    pub fn step(&mut self, grads: &GradStore) -> Result<f64> {
        let mut squared = 0.0f64;
        for slot in &self.slots {
            if let Some(g) = grads.get(slot.var.as_tensor()) {
                squared += g.sqr()?.sum_all()?.to_dtype(candle_core::DType::F64)?.to_scalar::<f64>()?;
            }
        }
        let norm = squared.sqrt();
        let clip = match self.params.max_grad_norm {
            Some(max) if norm > max && norm.is_finite() => max / norm,
            _ => 1.0,
        };
        self.step += 1;
        let p = self.params;
        let t = self.step as i32;
        let scale_m = 1.0 / (1.0 - p.beta1.powi(t));
        let scale_v = 1.0 / (1.0 - p.beta2.powi(t));
        for slot in &mut self.slots {
            let Some(g) = grads.get(slot.var.as_tensor()) else { continue };
            let g = if clip < 1.0 { (g * clip)? } else { g.clone() };
            let m = ((&slot.first_moment * p.beta1)? + (&g * (1.0 - p.beta1))?)?;
            let v = ((&slot.second_moment * p.beta2)? + (g.sqr()? * (1.0 - p.beta2))?)?;
            let update = ((&m * scale_m)? / ((&v * scale_v)?.sqrt()? + p.eps)?)?;
            let theta = (slot.var.as_tensor() * (1.0 - p.lr * p.weight_decay))?;
            slot.var.set(&(theta - (update * p.lr)?)?)?;
            slot.first_moment = m;
            slot.second_moment = v;
        }
        Ok(norm)
    }

    /// The moments as named tensors (`m.NAME`, `v.NAME`) plus `step` (a 1-element f64 tensor).
    pub fn state_tensors(&self) -> Result<HashMap<String, Tensor>> {
        let mut out = HashMap::with_capacity(self.slots.len() * 2 + 1);
        for slot in &self.slots {
            out.insert(format!("m.{}", slot.name), slot.first_moment.clone());
            out.insert(format!("v.{}", slot.name), slot.second_moment.clone());
        }
        let device = self.slots.first().map_or(candle_core::Device::Cpu, |s| s.var.device().clone());
        out.insert("step".into(), Tensor::new(&[self.step as f64], &device)?);
        Ok(out)
    }

    /// Restores [`state_tensors`](Self::state_tensors); every moment must be present with its
    /// variable's shape.
    pub fn load_state(&mut self, state: &HashMap<String, Tensor>) -> Result<()> {
        let get = |key: String, like: &Var| -> Result<Tensor> {
            let t = state.get(&key).ok_or_else(|| candle_core::Error::Msg(format!("optimizer state lacks {key}")))?;
            if t.dims() != like.dims() {
                candle_core::bail!("optimizer state {key} has shape {:?}, the variable {:?}", t.dims(), like.dims());
            }
            t.to_device(like.device())?.to_dtype(like.dtype())
        };
        let mut loaded = Vec::with_capacity(self.slots.len());
        for slot in &self.slots {
            loaded.push((get(format!("m.{}", slot.name), &slot.var)?, get(format!("v.{}", slot.name), &slot.var)?));
        }
        let step = state.get("step").ok_or_else(|| candle_core::Error::Msg("optimizer state lacks step".into()))?;
        let step = step.flatten_all()?.to_dtype(candle_core::DType::F64)?.to_vec1::<f64>()?;
        self.step = step.first().copied().unwrap_or(0.0) as u64;
        for (slot, (m, v)) in self.slots.iter_mut().zip(loaded) {
            slot.first_moment = m;
            slot.second_moment = v;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::{Init, VarBuilder};

    fn quadratic_loss(vm: &VarMap) -> Tensor {
        let vb = VarBuilder::from_varmap(vm, DType::F32, &Device::Cpu);
        let w = vb.get_with_hints(4, "w", Init::Const(0.0)).unwrap();
        let target = Tensor::new(&[1.0f32, -2.0, 3.0, 0.5], &Device::Cpu).unwrap();
        (w - target).unwrap().sqr().unwrap().sum_all().unwrap()
    }

    #[test]
    fn converges_on_a_quadratic_and_state_round_trips() {
        let vm = VarMap::new();
        quadratic_loss(&vm);
        let mut opt = AdamW::new(&vm, AdamWParams { lr: 0.05, ..Default::default() }).unwrap();
        for _ in 0..400 {
            let loss = quadratic_loss(&vm);
            opt.backward_step(&loss).unwrap();
        }
        let loss = quadratic_loss(&vm).to_scalar::<f32>().unwrap();
        assert!(loss < 1e-3, "{loss}");

        // A restored optimizer continues exactly like the original.
        let state = opt.state_tensors().unwrap();
        let vm2 = VarMap::new();
        quadratic_loss(&vm2);
        vm2.data().lock().unwrap()["w"].set(vm.data().lock().unwrap()["w"].as_tensor()).unwrap();
        let mut opt2 = AdamW::new(&vm2, *opt.params()).unwrap();
        opt2.load_state(&state).unwrap();
        assert_eq!(opt2.steps_taken(), 400);
        opt.backward_step(&quadratic_loss(&vm)).unwrap();
        opt2.backward_step(&quadratic_loss(&vm2)).unwrap();
        let w1 = vm.data().lock().unwrap()["w"].as_tensor().to_vec1::<f32>().unwrap();
        let w2 = vm2.data().lock().unwrap()["w"].as_tensor().to_vec1::<f32>().unwrap();
        assert_eq!(w1, w2);
    }

    #[test]
    fn reports_the_unclipped_norm_and_rejects_incomplete_state() {
        let vm = VarMap::new();
        quadratic_loss(&vm);
        let params = AdamWParams { lr: 0.1, max_grad_norm: Some(1e-3), ..Default::default() };
        let mut opt = AdamW::new(&vm, params).unwrap();
        let norm = opt.backward_step(&quadratic_loss(&vm)).unwrap();
        assert!(norm > 1.0, "{norm}");
        let mut missing = opt.state_tensors().unwrap();
        missing.remove("m.w");
        assert!(opt.load_state(&missing).is_err());
    }
}
