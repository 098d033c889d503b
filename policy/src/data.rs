//! Training data: episodes of observations, actions and rewards (from a dataset or made up
//! for tests), their min-max normalizer, and seeded batch sampling.

use candle_core::{Device, Result, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone)]
pub struct Episode {
    /// n × obs_dim, row-major.
    pub obs: Vec<f32>,
    /// n × action_dim.
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub success: bool,
}

impl Episode {
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    pub fn returns_to_go(&self) -> Vec<f32> {
        dexdiff_core::dataset::returns_to_go(&self.rewards)
    }
}

#[derive(Debug, Clone)]
pub struct Trajectories {
    pub obs_dim: usize,
    pub action_dim: usize,
    pub episodes: Vec<Episode>,
}

impl Trajectories {
    /// From a DexDiff dataset, optionally only the episodes of one strategy tuple.
    pub fn from_dataset(ds: &dexdiff_core::dataset::Dataset, strategy: Option<&str>) -> Self {
        let od = dexdiff_core::ObservationLayout::DIM;
        let ad = dexdiff_core::obs::ActionLayout::DIM;
        let episodes = ds
            .episodes_with(strategy)
            .into_iter()
            .map(|e| {
                let r = e.from_index..e.from_index + e.length;
                Episode {
                    obs: ds.states[r.start * od..r.end * od].to_vec(),
                    actions: ds.actions[r.start * ad..r.end * ad].to_vec(),
                    rewards: ds.rewards[r.clone()].to_vec(),
                    success: e.success,
                }
            })
            .collect();
        Self { obs_dim: od, action_dim: ad, episodes }
    }

    pub fn frames(&self) -> usize {
        self.episodes.iter().map(|e| e.len()).sum()
    }

    /// The return the policy is asked for at test time: the 90th percentile of the
    /// successful episodes' initial returns (of all episodes when none succeeded).
    pub fn target_return(&self) -> f64 {
        let mut r: Vec<f64> = self.episodes.iter().filter(|e| e.success).map(|e| e.returns_to_go()[0] as f64).collect();
        if r.is_empty() {
            r = self.episodes.iter().map(|e| e.returns_to_go()[0] as f64).collect();
        }
        r.sort_by(|a, b| a.total_cmp(b));
        r.get(((r.len() as f64 - 1.0) * 0.9).round() as usize).copied().unwrap_or(0.0)
    }
}

/// Per-dimension min-max map onto [-1, 1] (Diffusion Policy's "limits" normalizer); a
/// dimension whose range is under 1e-4 maps its value to 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MinMax {
    pub min: Vec<f32>,
    pub max: Vec<f32>,
}

impl MinMax {
    pub fn fit(rows: &[f32], dim: usize) -> Self {
        let mut min = vec![f32::INFINITY; dim];
        let mut max = vec![f32::NEG_INFINITY; dim];
        for r in rows.chunks(dim) {
            for j in 0..dim {
                min[j] = min[j].min(r[j]);
                max[j] = max[j].max(r[j]);
            }
        }
        Self { min, max }
    }

    pub fn dim(&self) -> usize {
        self.min.len()
    }

    pub fn normalize(&self, x: &[f32]) -> Vec<f32> {
        let d = self.dim();
        x.iter()
            .enumerate()
            .map(|(i, &v)| {
                let (lo, hi) = (self.min[i % d], self.max[i % d]);
                if hi - lo < 1e-4 {
                    0.0
                } else {
                    2.0 * (v - lo) / (hi - lo) - 1.0
                }
            })
            .collect()
    }

    pub fn denormalize(&self, x: &[f32]) -> Vec<f32> {
        let d = self.dim();
        x.iter()
            .enumerate()
            .map(|(i, &v)| {
                let (lo, hi) = (self.min[i % d], self.max[i % d]);
                if hi - lo < 1e-4 {
                    lo
                } else {
                    (v + 1.0) / 2.0 * (hi - lo) + lo
                }
            })
            .collect()
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    pub obs: MinMax,
    pub action: MinMax,
    pub rtg: MinMax,
}

impl Normalizer {
    pub fn fit(t: &Trajectories) -> Self {
        let obs: Vec<f32> = t.episodes.iter().flat_map(|e| e.obs.iter().copied()).collect();
        let act: Vec<f32> = t.episodes.iter().flat_map(|e| e.actions.iter().copied()).collect();
        let rtg: Vec<f32> = t.episodes.iter().flat_map(|e| e.returns_to_go()).collect();
        Self { obs: MinMax::fit(&obs, t.obs_dim), action: MinMax::fit(&act, t.action_dim), rtg: MinMax::fit(&rtg, 1) }
    }
}

/// Normalized episodes plus the index of every training window.
pub struct Prepared {
    pub obs_dim: usize,
    pub action_dim: usize,
    pub obs: Vec<Vec<f32>>,
    pub actions: Vec<Vec<f32>>,
    pub rtg: Vec<Vec<f32>>,
    /// (episode, t) of every frame.
    pub frames: Vec<(usize, usize)>,
}

impl Prepared {
    pub fn new(t: &Trajectories, norm: &Normalizer) -> Self {
        let mut frames = Vec::new();
        for (i, e) in t.episodes.iter().enumerate() {
            frames.extend((0..e.len()).map(|k| (i, k)));
        }
        Self {
            obs_dim: t.obs_dim,
            action_dim: t.action_dim,
            obs: t.episodes.iter().map(|e| norm.obs.normalize(&e.obs)).collect(),
            actions: t.episodes.iter().map(|e| norm.action.normalize(&e.actions)).collect(),
            rtg: t.episodes.iter().map(|e| norm.rtg.normalize(&e.returns_to_go())).collect(),
            frames,
        }
    }

    /// A batch of windows around frame t: observations t-T_o+1..=t and actions
    /// t-T_o+1..t-T_o+T_p, edge-padded; the return-to-go at t.
    pub fn window_batch(&self, rng: &mut ChaCha8Rng, b: usize, to: usize, tp: usize, dev: &Device) -> Result<(Tensor, Tensor, Tensor)> {
        let (od, ad) = (self.obs_dim, self.action_dim);
        let (mut o, mut a, mut r) = (Vec::with_capacity(b * to * od), Vec::with_capacity(b * tp * ad), Vec::with_capacity(b));
        for _ in 0..b {
            let (e, t) = self.frames[rng.gen_range(0..self.frames.len())];
            let n = self.rtg[e].len() as isize;
            let start = t as isize - to as isize + 1;
            let at = |i: isize| i.clamp(0, n - 1) as usize;
            for k in 0..to as isize {
                let f = at(start + k);
                o.extend_from_slice(&self.obs[e][f * od..(f + 1) * od]);
            }
            for k in 0..tp as isize {
                let f = at(start + k);
                a.extend_from_slice(&self.actions[e][f * ad..(f + 1) * ad]);
            }
            r.push(self.rtg[e][t]);
        }
        Ok((Tensor::from_vec(o, (b, to, od), dev)?, Tensor::from_vec(a, (b, tp, ad), dev)?, Tensor::from_vec(r, (b, 1), dev)?))
    }

    /// A batch of Decision-Transformer contexts: the K steps ending at t, left-padded with
    /// zeros (masked). Returns (rtg, states, actions, timesteps, valid).
    pub fn context_batch(&self, rng: &mut ChaCha8Rng, b: usize, k: usize, dev: &Device) -> Result<(Tensor, Tensor, Tensor, Tensor, Vec<Vec<bool>>)> {
        let (od, ad) = (self.obs_dim, self.action_dim);
        let (mut r, mut s, mut a, mut ts, mut valid) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..b {
            let (e, t) = self.frames[rng.gen_range(0..self.frames.len())];
            let mut v = Vec::with_capacity(k);
            for j in 0..k {
                let f = t as isize - (k - 1 - j) as isize;
                if f < 0 {
                    r.push(0.0);
                    s.extend(std::iter::repeat_n(0.0, od));
                    a.extend(std::iter::repeat_n(0.0, ad));
                    ts.push(0u32);
                    v.push(false);
                } else {
                    let f = f as usize;
                    r.push(self.rtg[e][f]);
                    s.extend_from_slice(&self.obs[e][f * od..(f + 1) * od]);
                    a.extend_from_slice(&self.actions[e][f * ad..(f + 1) * ad]);
                    ts.push(f.min(crate::models::DT_MAX_EPISODE_LEN - 1) as u32);
                    v.push(true);
                }
            }
            valid.push(v);
        }
        Ok((
            Tensor::from_vec(r, (b, k, 1), dev)?,
            Tensor::from_vec(s, (b, k, od), dev)?,
            Tensor::from_vec(a, (b, k, ad), dev)?,
            Tensor::from_vec(ts, (b, k), dev)?,
            valid,
        ))
    }
}

/// Standard normal samples from a seeded RNG (Box-Muller).
pub fn randn(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let u1: f64 = rng.gen_range(1e-12..1.0);
            let u2: f64 = rng.gen_range(0.0..1.0);
            ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
        })
        .collect()
}
