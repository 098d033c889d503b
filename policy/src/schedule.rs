//! DDPM with the squared-cosine ("squaredcos_cap_v2") schedule, ε-prediction, fixed-small
//! variance and clipping of the predicted sample to [-1, 1]; DDPM and DDIM (η = 0) samplers.
//! Our own code: candle's bundled squared-cosine schedule divides integers and is wrong.

/// ᾱ(t) = cos²(((t/T) + s)/(1 + s) · π/2), s = 0.008 (Nichol & Dhariwal).
fn alpha_bar_fn(t: f64) -> f64 {
    ((t + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2).cos().powi(2)
}

#[derive(Debug, Clone)]
pub struct NoiseSchedule {
    pub betas: Vec<f64>,
    pub alphas: Vec<f64>,
    pub alpha_bars: Vec<f64>,
}

impl NoiseSchedule {
    /// β_i = min(1 − ᾱ((i+1)/T)/ᾱ(i/T), 0.999).
    pub fn squared_cosine(steps: usize) -> Self {
        let n = steps as f64;
        let betas: Vec<f64> = (0..steps).map(|i| (1.0 - alpha_bar_fn((i + 1) as f64 / n) / alpha_bar_fn(i as f64 / n)).min(0.999)).collect();
        let alphas: Vec<f64> = betas.iter().map(|b| 1.0 - b).collect();
        let mut alpha_bars = Vec::with_capacity(steps);
        let mut acc = 1.0;
        for a in &alphas {
            acc *= a;
            alpha_bars.push(acc);
        }
        Self { betas, alphas, alpha_bars }
    }

    pub fn steps(&self) -> usize {
        self.betas.len()
    }

    /// x_k = √ᾱ_k·x₀ + √(1−ᾱ_k)·ε, element-wise over a batch with one k per sample.
    pub fn coefficients(&self, k: usize) -> (f64, f64) {
        let ab = self.alpha_bars[k];
        (ab.sqrt(), (1.0 - ab).sqrt())
    }

    /// The timesteps a sampler visits, high to low: every step for DDPM, evenly spaced
    /// ("leading", as diffusers) for DDIM with fewer steps.
    pub fn inference_timesteps(&self, n: usize) -> Vec<usize> {
        let n = n.clamp(1, self.steps());
        let ratio = self.steps() / n;
        (0..n).rev().map(|i| i * ratio).collect()
    }

    /// One DDPM step (fixed-small variance) from x_k given ε̂; `noise` ~ N(0, I) is used for k > 0.
    pub fn ddpm_step(&self, k: usize, x: &[f32], eps: &[f32], noise: &[f32], out: &mut [f32]) {
        let ab = self.alpha_bars[k];
        let ab_prev = if k > 0 { self.alpha_bars[k - 1] } else { 1.0 };
        let beta = self.betas[k];
        let alpha = self.alphas[k];
        let c0 = ab_prev.sqrt() * beta / (1.0 - ab);
        let ct = alpha.sqrt() * (1.0 - ab_prev) / (1.0 - ab);
        let sigma = if k > 0 { ((1.0 - ab_prev) / (1.0 - ab) * beta).max(1e-20).sqrt() } else { 0.0 };
        for i in 0..x.len() {
            let x0 = ((x[i] as f64 - (1.0 - ab).sqrt() * eps[i] as f64) / ab.sqrt()).clamp(-1.0, 1.0);
            out[i] = (c0 * x0 + ct * x[i] as f64 + sigma * noise[i] as f64) as f32;
        }
    }

    /// One DDIM step (η = 0) from timestep k to `k_prev` (None = the end, ᾱ = 1).
    pub fn ddim_step(&self, k: usize, k_prev: Option<usize>, x: &[f32], eps: &[f32], out: &mut [f32]) {
        let ab = self.alpha_bars[k];
        let ab_prev = k_prev.map(|p| self.alpha_bars[p]).unwrap_or(1.0);
        for i in 0..x.len() {
            let x0 = ((x[i] as f64 - (1.0 - ab).sqrt() * eps[i] as f64) / ab.sqrt()).clamp(-1.0, 1.0);
            // Recompute ε from the clipped x0 so the update stays consistent with it.
            let e = (x[i] as f64 - ab.sqrt() * x0) / (1.0 - ab).sqrt();
            out[i] = (ab_prev.sqrt() * x0 + (1.0 - ab_prev).sqrt() * e) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squared_cosine_matches_published_values() {
        let s = NoiseSchedule::squared_cosine(100);
        let close = |a: f64, b: f64, rel: f64| ((a - b) / b).abs() < rel;
        assert!(close(s.betas[0], 6.313e-4, 1e-3), "beta0 {}", s.betas[0]);
        assert!(close(s.betas[49], 0.03059, 1e-3), "beta49 {}", s.betas[49]);
        assert_eq!(s.betas[99], 0.999);
        assert!(close(s.alpha_bars[0], 0.99937, 1e-4));
        assert!(close(s.alpha_bars[49], 0.49384, 1e-4), "abar49 {}", s.alpha_bars[49]);
        assert!(close(s.alpha_bars[98], 2.43e-4, 1e-2), "abar98 {}", s.alpha_bars[98]);
        assert!(close(s.alpha_bars[99], 2.43e-7, 1e-2), "abar99 {}", s.alpha_bars[99]);
    }

    #[test]
    fn ddim_timesteps_are_leading_spaced() {
        let s = NoiseSchedule::squared_cosine(100);
        assert_eq!(s.inference_timesteps(10), vec![90, 80, 70, 60, 50, 40, 30, 20, 10, 0]);
        assert_eq!(s.inference_timesteps(100).len(), 100);
        assert_eq!(s.inference_timesteps(100)[0], 99);
    }

    #[test]
    fn samplers_recover_x0_from_the_exact_noise() {
        // With the true ε, one DDIM jump to the end returns x0 exactly, and DDPM's last
        // step (k = 0) returns the clipped x0.
        let s = NoiseSchedule::squared_cosine(100);
        let x0 = [0.3f32, -0.7, 0.9];
        let eps = [0.5f32, -1.2, 0.1];
        for k in [0usize, 10, 50, 90] {
            let (a, b) = s.coefficients(k);
            let xk: Vec<f32> = x0.iter().zip(&eps).map(|(x, e)| (a * *x as f64 + b * *e as f64) as f32).collect();
            let mut out = [0.0f32; 3];
            s.ddim_step(k, None, &xk, &eps, &mut out);
            for i in 0..3 {
                assert!((out[i] - x0[i]).abs() < 1e-3, "k {k}: {out:?}");
            }
        }
        let (a, b) = s.coefficients(0);
        let xk: Vec<f32> = x0.iter().zip(&eps).map(|(x, e)| (a * *x as f64 + b * *e as f64) as f32).collect();
        let mut out = [0.0f32; 3];
        s.ddpm_step(0, &xk, &eps, &[9.0; 3], &mut out);
        for i in 0..3 {
            assert!((out[i] - x0[i]).abs() < 1e-4);
        }
    }
}
