//! Seeded, deterministic noise as candle tensors.

use candle_core::{Device, Result, Shape, Tensor};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A ChaCha8 stream: the same seed gives the same tensors on every run and every machine of the
/// same float behaviour (samples are made on the CPU in a fixed order, then moved to the device).
#[derive(Debug, Clone)]
pub struct NoiseRng {
    rng: ChaCha8Rng,
    /// The second value of the last Box-Muller pair, not yet handed out.
    spare: Option<f32>,
}

impl NoiseRng {
    /// The stream of `seed` (the same as `with_stream(seed, 0)`).
    pub fn new(seed: u64) -> Self {
        Self { rng: ChaCha8Rng::seed_from_u64(seed), spare: None }
    }

    /// An independent stream of the same seed (for example one per data-loader worker).
    pub fn with_stream(seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Self { rng, spare: None }
    }

    /// The underlying generator, for anything else that needs seeded randomness.
    pub fn rng_mut(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
    }

    /// A uniform 64-bit integer straight from the generator.
    pub fn next_u64(&mut self) -> u64 {
        self.rng.next_u64()
    }

    /// A uniform sample in `[0, 1)`.
    pub fn uniform01(&mut self) -> f32 {
        self.rng.random::<f32>()
    }

    /// One standard normal sample (Box-Muller; both values of each pair are used).
    pub fn standard_normal(&mut self) -> f32 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        // 1 - u lies in (0, 1], so the logarithm is finite.
        let u1 = 1.0 - self.rng.random::<f64>();
        let u2 = self.rng.random::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some((r * s) as f32);
        (r * c) as f32
    }

    /// `n` standard normal samples, the values of `n` calls of [`NoiseRng::standard_normal`].
    pub fn normal_vec(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.standard_normal()).collect()
    }

    /// A tensor of standard normal samples (f32).
    pub fn normal<S: Into<Shape>>(&mut self, shape: S, device: &Device) -> Result<Tensor> {
        let shape = shape.into();
        let data = self.normal_vec(shape.elem_count());
        Tensor::from_vec(data, shape, device)
    }

    /// A tensor of uniform samples in `[lo, hi)` (f32).
    pub fn uniform<S: Into<Shape>>(&mut self, shape: S, lo: f32, hi: f32, device: &Device) -> Result<Tensor> {
        let shape = shape.into();
        let data: Vec<f32> = (0..shape.elem_count()).map(|_| lo + (hi - lo) * self.uniform01()).collect();
        Tensor::from_vec(data, shape, device)
    }

    /// A uniform integer in `0..n` (`n > 0`; 0 for `n == 0`).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 { 0 } else { self.rng.random_range(0..n) }
    }

    /// A random permutation of `0..n` (Fisher-Yates), for shuffling a data set each epoch.
    pub fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut order: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = self.rng.random_range(0..=i);
            order.swap(i, j);
        }
        order
    }
}

/// Re-draws every variable of `varmap` from `rng` in name order, so that a model's initial
/// weights are reproducible (candle cannot seed its CPU generator): weights (rank >= 2) uniform in
/// `±1/sqrt(fan_in)` (fan_in = all dimensions but the first, PyTorch's linear default), vectors
/// (biases, norms' shifts) zero, except variables named `*.weight` of rank 1 (norm gains) one.
pub fn reinit_varmap(varmap: &candle_nn::VarMap, rng: &mut NoiseRng) -> Result<()> {
    let data = varmap.data().lock().map_err(|_| candle_core::Error::Msg("VarMap lock poisoned".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let value = if dims.len() >= 2 {
            let fan_in: usize = dims[1..].iter().product();
            let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
            rng.uniform(dims.as_slice(), -bound, bound, var.device())?
        } else if name.ends_with(".weight") {
            Tensor::ones(dims.as_slice(), var.dtype(), var.device())?
        } else {
            Tensor::zeros(dims.as_slice(), var.dtype(), var.device())?
        };
        var.set(&value.to_dtype(var.dtype())?)?;
    }
    Ok(())
}

/// Replaces every variable of `varmap` by Gaussian noise with the variable's own mean and standard
/// deviation, in name order (the random-weights ablation, `--model random`: the same shapes and
/// scales as the trained model, nothing learned).
pub fn randomize_like(varmap: &candle_nn::VarMap, rng: &mut NoiseRng) -> Result<()> {
    let data = varmap.data().lock().map_err(|_| candle_core::Error::Msg("VarMap lock poisoned".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let values = var.as_tensor().flatten_all()?.to_dtype(candle_core::DType::F32)?.to_vec1::<f32>()?;
        let n = values.len().max(1) as f64;
        let mean = values.iter().map(|v| *v as f64).sum::<f64>() / n;
        let std = (values.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
        let noise: Vec<f32> =
            rng.normal_vec(values.len()).into_iter().map(|z| (mean + std * z as f64) as f32).collect();
        let value = Tensor::from_vec(noise, var.dims(), var.device())?;
        var.set(&value.to_dtype(var.dtype())?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_tensors_other_seed_other_tensors() {
        let device = Device::Cpu;
        let a = NoiseRng::new(7).normal((4, 8), &device).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let b = NoiseRng::new(7).normal((4, 8), &device).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let c = NoiseRng::new(8).normal((4, 8), &device).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        let s1 = NoiseRng::with_stream(7, 1).normal_vec(8);
        let s2 = NoiseRng::with_stream(7, 2).normal_vec(8);
        assert_ne!(s1, s2);
    }

    #[test]
    fn normal_samples_have_unit_moments() {
        let v = NoiseRng::new(1).normal_vec(200_000);
        let mean = v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / v.len() as f64;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
        assert!(v.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn reinit_makes_models_reproducible() {
        let make = || {
            let vm = candle_nn::VarMap::new();
            let vb = candle_nn::VarBuilder::from_varmap(&vm, candle_core::DType::F32, &Device::Cpu);
            candle_nn::linear(8, 4, vb.pp("fc")).unwrap();
            reinit_varmap(&vm, &mut NoiseRng::new(5)).unwrap();
            let data = vm.data().lock().unwrap();
            let w = data["fc.weight"].as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let b = data["fc.bias"].as_tensor().to_vec1::<f32>().unwrap();
            (w, b)
        };
        let (w1, b1) = make();
        let (w2, _) = make();
        assert_eq!(w1, w2);
        let bound = 1.0 / 8f32.sqrt();
        assert!(w1.iter().all(|v| v.abs() <= bound) && w1.iter().any(|v| *v != 0.0));
        assert!(b1.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn permutation_holds_every_index_once() {
        let mut p = NoiseRng::new(3).permutation(1000);
        assert_ne!(p, (0..1000).collect::<Vec<_>>());
        p.sort();
        assert_eq!(p, (0..1000).collect::<Vec<_>>());
        let u = NoiseRng::new(3).uniform(100, -2.0, 3.0, &Device::Cpu).unwrap().to_vec1::<f32>().unwrap();
        assert!(u.iter().all(|&x| (-2.0..3.0).contains(&x)));
    }
}
