//! Inference: a trained policy from its checkpoint, sampling action chunks (DDPM or DDIM)
//! with a denoising trace, and the receding-horizon controller used in closed loop.

use crate::checkpoint::{self, CheckpointError, CheckpointMeta};
use crate::config::{Method, PolicyConfig};
use crate::data::{randn, Normalizer};
use crate::models::{device, Net, DT_MAX_EPISODE_LEN};
use crate::schedule::NoiseSchedule;
use crate::train::{build, sorted_vars};
use candle_core::{Device, Tensor};
use dexdiff_nn::Ctx;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::path::Path;

pub struct Policy {
    pub cfg: PolicyConfig,
    pub norm: Normalizer,
    pub meta: CheckpointMeta,
    net: Net,
    sched: NoiseSchedule,
    dev: Device,
}

/// A sampled action chunk (T_p actions, unnormalized) and, when asked, every intermediate
/// chunk A^k from pure noise (k = K) to the result (k = 0).
#[derive(Debug, Clone)]
pub struct Sample {
    pub chunk: Vec<Vec<f64>>,
    pub trace: Vec<(usize, Vec<Vec<f64>>)>,
}

impl Policy {
    /// Loads a checkpoint directory; with `expect`, refuses one of another method.
    pub fn load(dir: &Path, expect: Option<Method>) -> anyhow::Result<Self> {
        let cfg = checkpoint::load_config(dir)?;
        if let Some(m) = expect {
            if m != cfg.method {
                return Err(CheckpointError::Invalid {
                    dir: dir.display().to_string(),
                    message: format!("expected a {} checkpoint, found a {} one", m.as_str(), cfg.method.as_str()),
                }
                .into());
            }
        }
        let (norm, meta) = checkpoint::load_meta(dir)?;
        let dev = device();
        let (vm, net) = build(&cfg, &dev)?;
        let vars = sorted_vars(&vm);
        let tensors = checkpoint::load_into(dir, "model.safetensors", &cfg, &vars, &dev)?;
        for ((_, v), t) in vars.iter().zip(&tensors) {
            v.set(t)?;
        }
        let sched = NoiseSchedule::squared_cosine(cfg.diffusion_steps);
        Ok(Self { cfg, norm, meta, net, sched, dev })
    }

    fn obs_tensor(&self, window: &[Vec<f64>]) -> anyhow::Result<Tensor> {
        let flat: Vec<f32> = window.iter().flat_map(|o| o.iter().map(|&v| v as f32)).collect();
        Ok(Tensor::from_vec(self.norm.obs.normalize(&flat), (1, window.len(), self.cfg.obs_dim), &self.dev)?)
    }

    fn unnormalize_chunk(&self, x: &[f32]) -> Vec<Vec<f64>> {
        self.norm.action.denormalize(x).chunks(self.cfg.action_dim).map(|c| c.iter().map(|&v| v as f64).collect()).collect()
    }

    /// An action chunk for an observation window (T_o observations, oldest first) and the
    /// return-to-go still wanted (ignored by methods that take none).
    pub fn sample(&self, window: &[Vec<f64>], rtg: f64, rng: &mut ChaCha8Rng, trace: bool) -> anyhow::Result<Sample> {
        anyhow::ensure!(window.len() == self.cfg.obs_horizon, "expected {} observations, got {}", self.cfg.obs_horizon, window.len());
        let obs = self.obs_tensor(window)?;
        let ctx = Ctx::eval();
        let (tp, ad) = (self.cfg.pred_horizon, self.cfg.action_dim);
        match self.cfg.method {
            Method::Bc => {
                let Net::Mlp(m) = &self.net else { unreachable!() };
                let x: Vec<f32> = m.forward(&obs)?.flatten_all()?.to_vec1()?;
                let chunk = self.unnormalize_chunk(&x);
                Ok(Sample { trace: if trace { vec![(0, chunk.clone())] } else { vec![] }, chunk })
            }
            Method::Dt => anyhow::bail!("the Decision Transformer acts from its context; use Controller"),
            _ => {
                let r = self.norm.rtg.normalize(&[rtg as f32]);
                let rtg_t = Tensor::from_vec(r, (1, 1), &self.dev)?;
                let mut x = randn(rng, tp * ad);
                let steps = if self.cfg.sampler == "ddpm" { self.sched.steps() } else { self.cfg.inference_steps };
                let ts = self.sched.inference_timesteps(steps);
                let mut tr = Vec::new();
                if trace {
                    tr.push((self.sched.steps(), self.unnormalize_chunk(&x)));
                }
                let mut next = vec![0.0f32; x.len()];
                for (i, &k) in ts.iter().enumerate() {
                    let xt = Tensor::from_vec(x.clone(), (1, tp, ad), &self.dev)?;
                    let eps: Vec<f32> = self
                        .net
                        .denoise(&xt, &[k as f32], &obs, if self.cfg.method == Method::Gcad { Some(&rtg_t) } else { None }, &ctx)?
                        .flatten_all()?
                        .to_vec1()?;
                    if self.cfg.sampler == "ddpm" {
                        let noise = randn(rng, x.len());
                        self.sched.ddpm_step(k, &x, &eps, &noise, &mut next);
                    } else {
                        self.sched.ddim_step(k, ts.get(i + 1).copied(), &x, &eps, &mut next);
                    }
                    std::mem::swap(&mut x, &mut next);
                    if trace {
                        tr.push((k, self.unnormalize_chunk(&x)));
                    }
                }
                Ok(Sample { chunk: self.unnormalize_chunk(&x), trace: tr })
            }
        }
    }

    /// DT: the next action from a context of (rtg, state, action, timestep), oldest first;
    /// the last action is a placeholder (it is what is predicted).
    fn dt_action(&self, ctx_r: &[f64], ctx_s: &[Vec<f64>], ctx_a: &[Vec<f64>], ctx_t: &[usize]) -> anyhow::Result<Vec<f64>> {
        let Net::Dt(dt) = &self.net else { unreachable!() };
        let k = self.cfg.net.context;
        let n = ctx_s.len().min(k);
        let pad = k - n;
        let (od, ad) = (self.cfg.obs_dim, self.cfg.action_dim);
        let mut r = vec![0.0f32; pad];
        let mut s = vec![0.0f32; pad * od];
        let mut a = vec![0.0f32; pad * ad];
        let mut t = vec![0u32; pad];
        let off = ctx_s.len() - n;
        for i in off..ctx_s.len() {
            r.extend(self.norm.rtg.normalize(&[ctx_r[i] as f32]));
            s.extend(self.norm.obs.normalize(&ctx_s[i].iter().map(|&v| v as f32).collect::<Vec<_>>()));
            a.extend(self.norm.action.normalize(&ctx_a[i].iter().map(|&v| v as f32).collect::<Vec<_>>()));
            t.push(ctx_t[i].min(DT_MAX_EPISODE_LEN - 1) as u32);
        }
        let valid = vec![(0..k).map(|i| i >= pad).collect::<Vec<_>>()];
        let d = &self.dev;
        let out = dt.forward(
            &Tensor::from_vec(r, (1, k, 1), d)?,
            &Tensor::from_vec(s, (1, k, od), d)?,
            &Tensor::from_vec(a, (1, k, ad), d)?,
            &Tensor::from_vec(t, (1, k), d)?,
            &valid,
            &Ctx::eval(),
        )?;
        let last: Vec<f32> = out.narrow(1, k - 1, 1)?.flatten_all()?.to_vec1()?;
        Ok(self.norm.action.denormalize(&last).into_iter().map(|v| v as f64).collect())
    }
}

/// Receding-horizon execution in closed loop: keeps the observation history and the
/// return-to-go (decremented by the rewards received, Decision-Transformer style), samples a
/// chunk when its queue is empty and executes T_a actions of it.
pub struct Controller {
    pub policy: std::sync::Arc<Policy>,
    obs: VecDeque<Vec<f64>>,
    queue: VecDeque<Vec<f64>>,
    pub rtg: f64,
    rng: ChaCha8Rng,
    t: usize,
    hist: (Vec<f64>, Vec<Vec<f64>>, Vec<Vec<f64>>, Vec<usize>),
    /// The last sample, with its denoising trace when tracing is on.
    pub last_sample: Option<Sample>,
    pub trace: bool,
    samples: usize,
}

impl Controller {
    pub fn new(policy: std::sync::Arc<Policy>, seed: u64) -> Self {
        Self {
            rtg: policy.meta.target_return,
            policy,
            obs: VecDeque::new(),
            queue: VecDeque::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            t: 0,
            hist: (vec![], vec![], vec![], vec![]),
            last_sample: None,
            trace: false,
            samples: 0,
        }
    }

    /// Starts an episode asking for `target` return (the checkpoint's target when None).
    pub fn reset(&mut self, target: Option<f64>) {
        self.obs.clear();
        self.queue.clear();
        self.rtg = target.unwrap_or(self.policy.meta.target_return);
        self.t = 0;
        self.hist = (vec![], vec![], vec![], vec![]);
        self.last_sample = None;
    }

    /// How many chunks (or, for DT, actions) the policy has sampled since it was made.
    pub fn samples_drawn(&self) -> usize {
        self.samples
    }

    /// The action for observation `obs`; `prev_reward` is the reward of the previous action.
    pub fn act(&mut self, obs: &[f64], prev_reward: Option<f64>) -> anyhow::Result<Vec<f64>> {
        if let Some(r) = prev_reward {
            self.rtg -= r;
        }
        let cfg = &self.policy.cfg;
        self.obs.push_back(obs.to_vec());
        while self.obs.len() > cfg.obs_horizon {
            self.obs.pop_front();
        }
        let a = if cfg.method == Method::Dt {
            let (r, s, a, t) = &mut self.hist;
            r.push(self.rtg);
            s.push(obs.to_vec());
            a.push(vec![0.0; cfg.action_dim]);
            t.push(self.t);
            let act = self.policy.dt_action(r, s, a, t)?;
            *a.last_mut().unwrap() = act.clone();
            act
        } else {
            if self.queue.is_empty() {
                // Pad a short history by repeating the first observation.
                let mut w: Vec<Vec<f64>> = self.obs.iter().cloned().collect();
                while w.len() < cfg.obs_horizon {
                    w.insert(0, w[0].clone());
                }
                let s = self.policy.sample(&w, self.rtg, &mut self.rng, self.trace)?;
                let start = cfg.obs_horizon - 1;
                self.queue.extend(s.chunk[start..start + cfg.action_horizon].iter().cloned());
                self.last_sample = Some(s);
                self.samples += 1;
            }
            self.queue.pop_front().unwrap()
        };
        self.t += 1;
        Ok(a.into_iter().map(|v| v.clamp(-1.0, 1.0)).collect())
    }
}
