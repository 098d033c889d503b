//! The pieces of a training loop that every model here shares: variables in a stable order,
//! warm-up plus cosine learning rate, global-norm gradient clipping and EMA weights.

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use candle_nn::VarMap;

/// Variables in a stable (name) order.
pub fn sorted_vars(vm: &VarMap) -> Vec<(String, Var)> {
    let mut v: Vec<(String, Var)> = vm.data().lock().unwrap().iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// Linear warm-up over `warmup` steps to `lr`, then a cosine decay to 0 at `total`.
pub fn warmup_cosine(lr: f64, warmup: usize, total: usize, step: usize) -> f64 {
    if step < warmup {
        return lr * (step + 1) as f64 / warmup as f64;
    }
    let p = (step - warmup) as f64 / total.saturating_sub(warmup).max(1) as f64;
    lr * 0.5 * (1.0 + (std::f64::consts::PI * p.min(1.0)).cos())
}

/// Scales the gradients of `vars` so their global L2 norm is at most `max_norm` (candle's
/// optimizers have no clipping); returns the norm before clipping.
pub fn clip_grad_norm(grads: &mut GradStore, vars: &[(String, Var)], max_norm: f64) -> Result<f64> {
    let mut sq = 0.0f64;
    for (_, v) in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
    }
    let norm = sq.sqrt();
    if norm > max_norm {
        let s = max_norm / (norm + 1e-6);
        for (_, v) in vars {
            if let Some(g) = grads.remove(v.as_tensor()) {
                grads.insert(v.as_tensor(), (g * s)?);
            }
        }
    }
    Ok(norm)
}

/// Diffusion Policy's EMA warm-up: decay 1 − (1 + step)^−power, capped at `max` (0 at step 0).
pub fn ema_decay(power: f64, max: f64, step: usize) -> f64 {
    if step == 0 {
        return 0.0;
    }
    (1.0 - (1.0 + step as f64).powf(-power)).clamp(0.0, max)
}

/// `ema ← d·ema + (1−d)·var`, detached: an EMA that kept the graph would grow with every step.
pub fn ema_update(ema: &mut [Tensor], vars: &[(String, Var)], d: f64) -> Result<()> {
    for (e, (_, v)) in ema.iter_mut().zip(vars) {
        *e = ((&*e * d)? + (v.as_tensor().detach() * (1.0 - d))?)?.detach();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_cosine_reaches_zero() {
        assert!((warmup_cosine(1e-3, 10, 110, 0) - 1e-4).abs() < 1e-12);
        assert!((warmup_cosine(1e-3, 10, 110, 9) - 1e-3).abs() < 1e-12);
        assert!((warmup_cosine(1e-3, 10, 110, 60) - 5e-4).abs() < 1e-12);
        assert!(warmup_cosine(1e-3, 10, 110, 110).abs() < 1e-12);
    }
}
