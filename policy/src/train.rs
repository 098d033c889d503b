//! The training loop shared by all five methods: seeded init, AdamW with decay and no-decay
//! groups, warm-up plus cosine learning rate, gradient clipping, EMA weights, a loss log,
//! checkpoints and resume.

use crate::checkpoint::{self, CheckpointMeta};
use crate::config::{Method, PolicyConfig};
use crate::data::{randn, Normalizer, Prepared, Trajectories};
use crate::models::{device, Net};
use crate::schedule::NoiseSchedule;
use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Result, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use dexdiff_nn::Ctx;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io::Write;
use std::path::Path;

pub use dexdiff_nn::optim::sorted_vars;

fn is_embedding(name: &str) -> bool {
    name.ends_with("pos_emb") || name.contains("embed_timestep")
}

/// Deterministic initialization from the run's seed: Diffusion Policy's N(0, 0.02) for the
/// transformer family, PyTorch's default U(±1/√fan_in) for the others; norms at 1 and 0.
pub fn init_weights(vm: &VarMap, method: Method, seed: u64) -> Result<()> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1417);
    for (name, var) in sorted_vars(vm) {
        let shape = var.shape().clone();
        let dims = shape.dims().to_vec();
        let n = shape.elem_count();
        let values: Vec<f32> = if dims.len() == 1 {
            if name.ends_with("weight") {
                vec![1.0; n]
            } else {
                vec![0.0; n]
            }
        } else if is_embedding(&name) || matches!(method, Method::Gcad | Method::Dpt | Method::Dt) {
            randn(&mut rng, n).into_iter().map(|v| v * 0.02).collect()
        } else {
            let fan_in: usize = dims[1..].iter().product();
            let b = 1.0 / (fan_in as f64).sqrt();
            (0..n).map(|_| rng.gen_range(-b..b) as f32).collect()
        };
        var.set(&Tensor::from_vec(values, shape, var.device())?)?;
    }
    Ok(())
}

/// The network's parameters: a VarMap and the net built on it.
pub fn build(cfg: &PolicyConfig, dev: &Device) -> Result<(VarMap, Net)> {
    let vm = VarMap::new();
    let net = Net::new(cfg, VarBuilder::from_varmap(&vm, DType::F32, dev))?;
    Ok((vm, net))
}

/// One training batch with its regression targets. It is drawn whole on the caller's thread,
/// so the random stream is the same however many threads then compute it.
pub enum Batch {
    /// A diffusion method: noisy action chunks at steps `k`, the noise to predict.
    Denoise { noisy: Tensor, k: Vec<f32>, obs: Tensor, rtg: Option<Tensor>, target: Tensor },
    /// BC: observation windows and their action chunks.
    Mlp { obs: Tensor, target: Tensor },
    /// DT: contexts, the actions to predict and which steps are real (not padding).
    Context { rtg: Tensor, states: Tensor, actions: Tensor, timesteps: Tensor, valid: Vec<Vec<bool>> },
}

impl Batch {
    pub fn draw(cfg: &PolicyConfig, sched: &NoiseSchedule, data: &Prepared, rng: &mut ChaCha8Rng, dev: &Device) -> Result<Self> {
        let b = cfg.train.batch_size;
        Ok(match cfg.method {
            Method::Gcad | Method::Dpt | Method::Dpc => {
                let (obs, act, rtg) = data.window_batch(rng, b, cfg.obs_horizon, cfg.pred_horizon, dev)?;
                let ks: Vec<usize> = (0..b).map(|_| rng.gen_range(0..sched.steps())).collect();
                let (ca, cb): (Vec<f32>, Vec<f32>) = ks
                    .iter()
                    .map(|&k| {
                        let (a, c) = sched.coefficients(k);
                        (a as f32, c as f32)
                    })
                    .unzip();
                let eps = Tensor::from_vec(randn(rng, act.elem_count()), act.shape(), dev)?;
                let ca = Tensor::from_vec(ca, (b, 1, 1), dev)?;
                let cb = Tensor::from_vec(cb, (b, 1, 1), dev)?;
                let noisy = (act.broadcast_mul(&ca)? + eps.broadcast_mul(&cb)?)?;
                let k = ks.iter().map(|&k| k as f32).collect();
                Batch::Denoise { noisy, k, obs, rtg: (cfg.method == Method::Gcad).then_some(rtg), target: eps }
            }
            Method::Bc => {
                let (obs, target, _) = data.window_batch(rng, b, cfg.obs_horizon, cfg.pred_horizon, dev)?;
                Batch::Mlp { obs, target }
            }
            Method::Dt => {
                let (rtg, states, actions, timesteps, valid) = data.context_batch(rng, b, cfg.net.context, dev)?;
                Batch::Context { rtg, states, actions, timesteps, valid }
            }
        })
    }

    fn len(&self) -> usize {
        match self {
            Batch::Denoise { k, .. } => k.len(),
            Batch::Mlp { obs, .. } => obs.dim(0).unwrap_or(0),
            Batch::Context { valid, .. } => valid.len(),
        }
    }

    /// How many squared errors the loss averages over (DT counts only real steps).
    pub fn error_count(&self) -> Result<f64> {
        Ok(match self {
            Batch::Denoise { target, .. } | Batch::Mlp { target, .. } => target.elem_count() as f64,
            Batch::Context { actions, valid, .. } => {
                let real = valid.iter().flatten().filter(|&&v| v).count();
                (real.max(1) * actions.dim(2)?) as f64
            }
        })
    }

    /// Rows `start..start + len`.
    fn rows(&self, start: usize, len: usize) -> Result<Self> {
        let n = |t: &Tensor| t.narrow(0, start, len);
        Ok(match self {
            Batch::Denoise { noisy, k, obs, rtg, target } => {
                Batch::Denoise { noisy: n(noisy)?, k: k[start..start + len].to_vec(), obs: n(obs)?, rtg: rtg.as_ref().map(n).transpose()?, target: n(target)? }
            }
            Batch::Mlp { obs, target } => Batch::Mlp { obs: n(obs)?, target: n(target)? },
            Batch::Context { rtg, states, actions, timesteps, valid } => {
                Batch::Context { rtg: n(rtg)?, states: n(states)?, actions: n(actions)?, timesteps: n(timesteps)?, valid: valid[start..start + len].to_vec() }
            }
        })
    }

    /// The batch cut into `parts` nearly equal runs of rows (fewer when it has fewer rows).
    pub fn split(&self, parts: usize) -> Result<Vec<Self>> {
        let b = self.len();
        let parts = parts.clamp(1, b.max(1));
        let mut out = Vec::with_capacity(parts);
        let mut start = 0;
        for i in 0..parts {
            let len = b / parts + usize::from(i < b % parts);
            out.push(self.rows(start, len)?);
            start += len;
        }
        Ok(out)
    }
}

/// The sum of the batch's squared errors; the loss is this over the whole batch's
/// `error_count`, so the parts of a split batch add up to the whole one's loss and gradient.
pub fn squared_error_sum(net: &Net, batch: &Batch, ctx: &Ctx) -> Result<Tensor> {
    match (batch, net) {
        (Batch::Denoise { noisy, k, obs, rtg, target }, _) => (net.denoise(noisy, k, obs, rtg.as_ref(), ctx)? - target)?.sqr()?.sum_all(),
        (Batch::Mlp { obs, target }, Net::Mlp(m)) => (m.forward(obs)? - target)?.sqr()?.sum_all(),
        (Batch::Context { rtg, states, actions, timesteps, valid }, Net::Dt(dt)) => {
            let pred = dt.forward(rtg, states, actions, timesteps, valid, ctx)?;
            let (b, k, _) = actions.dims3()?;
            let m: Vec<f32> = valid.iter().flatten().map(|&v| v as u8 as f32).collect();
            let mask = Tensor::from_vec(m, (b, k, 1), actions.device())?;
            (pred - actions)?.sqr()?.broadcast_mul(&mask)?.sum_all()
        }
        _ => candle_core::bail!("the batch does not fit the network"),
    }
}

/// One batch's loss for the method.
pub fn batch_loss(cfg: &PolicyConfig, net: &Net, sched: &NoiseSchedule, data: &Prepared, rng: &mut ChaCha8Rng, ctx: &Ctx, dev: &Device) -> Result<Tensor> {
    let batch = Batch::draw(cfg, sched, data, rng, dev)?;
    squared_error_sum(net, &batch, ctx)? / batch.error_count()?
}

/// The batch's loss and gradients, data-parallel: each context takes a part of the batch
/// through its own graph on its own thread, and the parts' gradients are summed. With one
/// context it all runs here. (candle's own threads do not pay at these sizes; see BENCHMARKS.md.)
pub fn loss_and_gradients(net: &Net, batch: &Batch, vars: &[(String, Var)], ctxs: &mut [Ctx]) -> Result<(f64, GradStore)> {
    let count = batch.error_count()?;
    let part = |batch: &Batch, ctx: &Ctx| -> Result<(f64, GradStore)> {
        let loss = (squared_error_sum(net, batch, ctx)? / count)?;
        Ok((loss.to_scalar::<f32>()? as f64, loss.backward()?))
    };
    if ctxs.len() <= 1 {
        let ctx = ctxs.first().ok_or_else(|| candle_core::Error::Msg("no training context".into()))?;
        return part(batch, ctx);
    }
    let parts = batch.split(ctxs.len())?;
    let results: Vec<Result<(f64, GradStore)>> = std::thread::scope(|s| {
        let handles: Vec<_> = parts.iter().zip(ctxs.iter_mut()).map(|(b, ctx)| s.spawn(move || part(b, ctx))).collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(candle_core::Error::Msg("a training thread panicked".into())))).collect()
    });
    let mut results = results.into_iter();
    let (mut loss, mut grads) = results.next().expect("at least one part")?;
    for r in results {
        let (l, g) = r?;
        loss += l;
        for (_, v) in vars {
            if let Some(gv) = g.get(v.as_tensor()) {
                let sum = match grads.remove(v.as_tensor()) {
                    Some(acc) => (acc + gv)?,
                    None => gv.clone(),
                };
                grads.insert(v.as_tensor(), sum);
            }
        }
    }
    Ok((loss, grads))
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct TrainReport {
    pub method: Method,
    pub steps: usize,
    pub start_step: usize,
    pub final_loss: f64,
    pub wall_time_s: f64,
    pub samples_per_s: f64,
    pub threads: usize,
    pub parameters: usize,
    pub episodes: usize,
    pub frames: usize,
    pub target_return: f64,
    pub checkpoint: String,
}

fn lr_at(cfg: &PolicyConfig, step: usize) -> f64 {
    dexdiff_nn::optim::warmup_cosine(cfg.train.lr, cfg.train.warmup_steps, cfg.train.steps, step)
}

/// Trains `cfg.method` on `data` into the run directory `out` on `threads` data-parallel
/// threads; `on_step(step, loss)` returns false to stop early (the last state is still
/// saved). With `resume`, training continues from that checkpoint's raw weights, EMA and
/// step (AdamW moments restart).
pub fn train(
    cfg: &PolicyConfig,
    data: &Trajectories,
    out: &Path,
    resume: Option<&Path>,
    threads: usize,
    mut on_step: impl FnMut(usize, f64) -> bool,
) -> anyhow::Result<TrainReport> {
    cfg.validate().map_err(anyhow::Error::msg)?;
    if data.episodes.is_empty() {
        anyhow::bail!("no episodes to train on");
    }
    if data.obs_dim != cfg.obs_dim || data.action_dim != cfg.action_dim {
        anyhow::bail!("data has obs/action dims {}/{}, the config {}/{}", data.obs_dim, data.action_dim, cfg.obs_dim, cfg.action_dim);
    }
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("config.json"), serde_json::to_string_pretty(cfg)?)?;
    let dev = device();
    let (vm, net) = build(cfg, &dev)?;
    init_weights(&vm, cfg.method, cfg.seed)?;
    let vars = sorted_vars(&vm);
    let norm = Normalizer::fit(data);
    let mut start = 0;
    let mut ema: Vec<Tensor> = vars.iter().map(|(_, v)| v.as_tensor().detach().copy()).collect::<Result<_>>()?;
    if let Some(dir) = resume {
        let state = checkpoint::load_training_state(dir, cfg, &vars, &dev)?;
        start = state.step;
        ema = state.ema;
    }
    let data_prep = Prepared::new(data, &norm);
    let sched = NoiseSchedule::squared_cosine(cfg.diffusion_steps);
    let (decay, no_decay): (Vec<_>, Vec<_>) = vars.iter().partition(|(n, v)| v.rank() >= 2 && !is_embedding(n));
    let params = |wd: f64| ParamsAdamW { lr: cfg.train.lr, beta1: cfg.train.beta1, beta2: cfg.train.beta2, eps: 1e-8, weight_decay: wd };
    let mut opt_decay = AdamW::new(decay.iter().map(|(_, v)| v.clone()).collect(), params(cfg.train.weight_decay))?;
    let mut opt_plain = AdamW::new(no_decay.iter().map(|(_, v)| v.clone()).collect(), params(0.0))?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_add(start as u64 * 7919));
    // One dropout stream per thread; the first is the one a single-threaded run uses.
    let mut ctxs: Vec<Ctx> = (0..threads.max(1) as u64).map(|i| Ctx::train(cfg.seed ^ start as u64 ^ (i << 32))).collect();
    let mut log = std::fs::OpenOptions::new().create(true).append(true).open(out.join("loss.csv"))?;
    if start == 0 {
        writeln!(log, "step,loss,lr")?;
    }
    let target_return = data.target_return();
    let t0 = std::time::Instant::now();
    let mut last_loss = f64::NAN;
    let mut step = start;
    let save = |step: usize, loss: f64, ema: &[Tensor]| -> anyhow::Result<()> {
        let meta = CheckpointMeta { step, loss, target_return, episodes: data.episodes.len(), frames: data.frames() };
        checkpoint::save(&out.join("checkpoint"), cfg, &norm, &meta, &vars, ema)?;
        Ok(())
    };
    while step < cfg.train.steps {
        let lr = lr_at(cfg, step);
        opt_decay.set_learning_rate(lr);
        opt_plain.set_learning_rate(lr);
        let batch = Batch::draw(cfg, &sched, &data_prep, &mut rng, &dev)?;
        let (loss, mut grads) = loss_and_gradients(&net, &batch, &vars, &mut ctxs)?;
        dexdiff_nn::optim::clip_grad_norm(&mut grads, &vars, cfg.train.grad_clip)?;
        opt_decay.step(&grads)?;
        opt_plain.step(&grads)?;
        dexdiff_nn::optim::ema_update(&mut ema, &vars, dexdiff_nn::optim::ema_decay(cfg.train.ema_power, cfg.train.ema_max, step))?;
        last_loss = loss;
        step += 1;
        if step % 50 == 0 || step == cfg.train.steps {
            writeln!(log, "{step},{last_loss:.6},{lr:.3e}")?;
        }
        if cfg.train.checkpoint_every > 0 && step % cfg.train.checkpoint_every == 0 && step < cfg.train.steps {
            save(step, last_loss, &ema)?;
        }
        if !on_step(step, last_loss) {
            break;
        }
    }
    save(step, last_loss, &ema)?;
    let wall = t0.elapsed().as_secs_f64();
    let parameters = vars.iter().map(|(_, v)| v.elem_count()).sum();
    Ok(TrainReport {
        method: cfg.method,
        steps: step,
        start_step: start,
        final_loss: last_loss,
        wall_time_s: wall,
        samples_per_s: ((step - start) * cfg.train.batch_size) as f64 / wall.max(1e-9),
        threads: threads.max(1),
        parameters,
        episodes: data.episodes.len(),
        frames: data.frames(),
        target_return,
        checkpoint: out.join("checkpoint").display().to_string(),
    })
}
