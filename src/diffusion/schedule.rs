//! The noise schedule (cosine, Nichol & Dhariwal) and the strided DDIM step sequence the sampler uses.

/// Cumulative signal levels of a cosine schedule with `steps` steps: `alpha_bar[t]` for t in 0..steps,
/// from nearly clean (t = 0) to nearly pure noise (t = steps - 1).
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseSchedule {
    /// Signal level per step, decreasing, clamped to 1e-4..=0.9999.
    pub alpha_bar: Vec<f32>,
}

impl NoiseSchedule {
    /// The cosine schedule of Nichol & Dhariwal (offset s = 0.008) with `steps` steps.
    pub fn cosine(steps: usize) -> Self {
        let s = 0.008f64;
        let f = |t: f64| ((t / steps as f64 + s) / (1.0 + s) * std::f64::consts::FRAC_PI_2).cos().powi(2);
        let alpha_bar = (0..steps).map(|t| ((f(t as f64 + 1.0) / f(0.0)) as f32).clamp(1e-4, 0.9999)).collect();
        Self { alpha_bar }
    }

    /// Steps of the schedule (the length of `alpha_bar`).
    pub fn steps(&self) -> usize {
        self.alpha_bar.len()
    }

    /// The `count` training steps the sampler visits, from the noisiest down to 0, evenly strided.
    pub fn sampling_steps(&self, count: usize) -> Vec<usize> {
        let n = self.steps();
        let count = count.clamp(1, n);
        (0..count).map(|i| ((n - 1) as f64 * (1.0 - i as f64 / count as f64)).round() as usize).collect()
    }
}

/// One deterministic DDIM step: from `x_t` at signal level `alpha_bar` and the model's clean
/// prediction `x0`, the sample at the next level `alpha_bar_next`, along the same noise direction.
/// The sampler steps with it, and so do the training rollouts of `TrainConfig::own_prefix`.
pub fn ddim_step(
    x_t: &candle_core::Tensor,
    x0: &candle_core::Tensor,
    alpha_bar: f64,
    alpha_bar_next: f64,
) -> candle_core::Result<candle_core::Tensor> {
    let eps = ((x_t - (x0 * alpha_bar.sqrt())?)? / (1.0 - alpha_bar).sqrt())?;
    (x0 * alpha_bar_next.sqrt())? + (eps * (1.0 - alpha_bar_next).sqrt())?
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_schedule_goes_from_clean_to_noise_and_strides_end_near_zero() {
        let s = NoiseSchedule::cosine(100);
        assert!(s.alpha_bar[0] > 0.99 && s.alpha_bar[99] < 0.01);
        assert!(s.alpha_bar.windows(2).all(|w| w[1] <= w[0]));
        let steps = s.sampling_steps(10);
        assert_eq!(steps.len(), 10);
        assert_eq!(steps[0], 99);
        assert!(steps.windows(2).all(|w| w[1] < w[0]));
        assert!(*steps.last().unwrap() <= 10);
    }
}
