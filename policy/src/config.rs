//! Policy configs: the method, its sizes and its training settings, saved with every run
//! and every checkpoint. Presets: `paper` (the paper's/Diffusion Policy's sizes) and `cpu`
//! (sized for this 2-core machine), plus `tiny` for tests.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Goal-conditioned action diffusion: DP-T's transformer plus a return-to-go token.
    Gcad,
    /// Diffusion Policy, transformer denoiser.
    Dpt,
    /// Diffusion Policy, conditional 1-D U-Net with FiLM.
    Dpc,
    /// Behaviour cloning: an MLP from the observation window to the action chunk.
    Bc,
    /// Decision Transformer.
    Dt,
}

impl Method {
    pub const ALL: [Method; 5] = [Method::Gcad, Method::Dpt, Method::Dpc, Method::Bc, Method::Dt];

    pub fn as_str(self) -> &'static str {
        match self {
            Method::Gcad => "gcad",
            Method::Dpt => "dpt",
            Method::Dpc => "dpc",
            Method::Bc => "bc",
            Method::Dt => "dt",
        }
    }

    pub fn is_diffusion(self) -> bool {
        matches!(self, Method::Gcad | Method::Dpt | Method::Dpc)
    }

    /// Whether the method is given the return-to-go.
    pub fn uses_return(self) -> bool {
        matches!(self, Method::Gcad | Method::Dt)
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Method::ALL.iter().copied().find(|m| m.as_str() == s).ok_or_else(|| format!("unknown method '{s}' (gcad, dpt, dpc, bc, dt)"))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetConfig {
    /// Transformer width (GCAD, DP-T, DT), or the U-Net's step-embedding width (DP-C).
    pub n_emb: usize,
    pub n_layer: usize,
    pub n_head: usize,
    pub p_drop_attn: f64,
    /// DP-C channel widths per level.
    pub down_dims: Vec<usize>,
    pub kernel_size: usize,
    pub n_groups: usize,
    /// BC hidden widths.
    pub mlp_hidden: Vec<usize>,
    /// DT context length.
    pub context: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub steps: usize,
    pub batch_size: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub warmup_steps: usize,
    pub grad_clip: f64,
    pub ema_power: f64,
    pub ema_max: f64,
    /// Write a checkpoint every this many steps (0 = only at the end).
    pub checkpoint_every: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyConfig {
    pub method: Method,
    pub preset: String,
    pub obs_dim: usize,
    pub action_dim: usize,
    pub obs_horizon: usize,
    pub pred_horizon: usize,
    pub action_horizon: usize,
    pub diffusion_steps: usize,
    /// Inference: "ddpm" or "ddim", and how many steps.
    pub sampler: String,
    pub inference_steps: usize,
    pub net: NetConfig,
    pub train: TrainConfig,
    /// Only episodes with this strategy tuple, when set.
    pub strategy: Option<String>,
    pub seed: u64,
}

impl PolicyConfig {
    pub fn preset(method: Method, preset: &str, obs_dim: usize, action_dim: usize) -> Result<Self, String> {
        let (net, train, pred) = match preset {
            // Diffusion Policy's low-dim transformer and U-Net sizes; DT's defaults.
            "paper" => (
                NetConfig {
                    n_emb: if method == Method::Dt { 128 } else { 256 },
                    n_layer: if method == Method::Dt { 3 } else { 8 },
                    n_head: if method == Method::Dt { 1 } else { 4 },
                    p_drop_attn: if method == Method::Dt { 0.1 } else { 0.3 },
                    down_dims: vec![256, 512, 1024],
                    kernel_size: 5,
                    n_groups: 8,
                    mlp_hidden: vec![256, 256, 256],
                    context: 20,
                },
                TrainConfig {
                    steps: 100_000,
                    batch_size: if method == Method::Dt { 64 } else { 256 },
                    lr: 1e-4,
                    weight_decay: 1e-3,
                    beta1: if method == Method::Dpc { 0.95 } else { 0.9 },
                    beta2: if method == Method::Dpc { 0.999 } else { 0.95 },
                    warmup_steps: 1000,
                    grad_clip: if method == Method::Dt { 0.25 } else { 1.0 },
                    ema_power: 0.75,
                    ema_max: 0.9999,
                    checkpoint_every: 10_000,
                },
                16,
            ),
            // Sized for 2 CPU cores: small, trained for many steps.
            "cpu" => (
                NetConfig {
                    n_emb: if method == Method::Dpc { 64 } else { 64 },
                    n_layer: 2,
                    n_head: 4,
                    p_drop_attn: 0.0,
                    down_dims: vec![64, 128],
                    kernel_size: 5,
                    n_groups: 8,
                    mlp_hidden: vec![256, 256, 256],
                    context: 20,
                },
                // Measured on basic (results/basic-closed-loop.md): per minute of one core,
                // batch 64 at lr 1e-3 beat batch 256 at 3e-4 (8/35 vs 3/35 closed loop).
                // GCAD's closed-loop success stops rising by ~45 000 steps of a 90 000-step
                // schedule and a 60 000-step schedule ends as high (results/gcad-basic-steps):
                // 60 000 steps, ~26 minutes with `--threads 2` here. DP-T is the same network.
                TrainConfig {
                    steps: if matches!(method, Method::Gcad | Method::Dpt) { 60_000 } else { 30_000 },
                    batch_size: 64,
                    lr: 1e-3,
                    weight_decay: 1e-3,
                    beta1: 0.9,
                    beta2: 0.95,
                    warmup_steps: 500,
                    grad_clip: 1.0,
                    ema_power: 0.75,
                    ema_max: 0.9999,
                    checkpoint_every: 5_000,
                },
                8,
            ),
            // For tests: seconds, not minutes.
            "tiny" => (
                NetConfig {
                    n_emb: 32,
                    n_layer: 1,
                    n_head: 2,
                    p_drop_attn: 0.0,
                    down_dims: vec![16, 32],
                    kernel_size: 3,
                    n_groups: 4,
                    mlp_hidden: vec![64, 64],
                    context: 4,
                },
                TrainConfig {
                    steps: 300,
                    batch_size: 64,
                    lr: if method == Method::Dpc { 5e-4 } else { 2e-3 },
                    weight_decay: 0.0,
                    beta1: 0.9,
                    beta2: 0.95,
                    warmup_steps: 20,
                    grad_clip: 1.0,
                    ema_power: 0.75,
                    ema_max: 0.99,
                    checkpoint_every: 0,
                },
                4,
            ),
            other => return Err(format!("unknown preset '{other}' (paper, cpu, tiny)")),
        };
        Ok(Self {
            method,
            preset: preset.to_string(),
            obs_dim,
            action_dim,
            obs_horizon: 2,
            pred_horizon: pred,
            action_horizon: 2,
            diffusion_steps: 100,
            sampler: "ddim".into(),
            inference_steps: 10,
            net,
            train,
            strategy: None,
            seed: 0,
        })
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.action_horizon + self.obs_horizon - 1 > self.pred_horizon && self.method != Method::Dt {
            return Err(format!(
                "pred_horizon {} must cover obs_horizon - 1 + action_horizon = {}",
                self.pred_horizon,
                self.obs_horizon - 1 + self.action_horizon
            ));
        }
        if self.method == Method::Dpc {
            let f = 1 << (self.net.down_dims.len() - 1);
            if self.pred_horizon % f != 0 {
                return Err(format!("DP-C needs pred_horizon divisible by {f}, got {}", self.pred_horizon));
            }
            if self.net.down_dims.iter().any(|c| c % self.net.n_groups != 0) {
                return Err("DP-C channel widths must be divisible by n_groups".into());
            }
        }
        if matches!(self.method, Method::Gcad | Method::Dpt | Method::Dt) && self.net.n_emb % self.net.n_head != 0 {
            return Err("n_emb must be divisible by n_head".into());
        }
        if !matches!(self.sampler.as_str(), "ddpm" | "ddim") {
            return Err(format!("sampler '{}' is neither ddpm nor ddim", self.sampler));
        }
        Ok(())
    }
}
