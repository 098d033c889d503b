//! The networks: GCAD / DP-T (Diffusion Policy's transformer denoiser, GCAD with a
//! return-to-go condition token), DP-C (conditional 1-D U-Net with FiLM), BC (MLP) and
//! Decision Transformer.

use crate::config::{Method, PolicyConfig};
use candle_core::{Module, Result, Tensor};
use candle_nn::{GroupNorm, VarBuilder};
use dexdiff_nn::{add_broadcast_param, additive_mask, linear, mish, sinusoidal, Attention, Conv1dP, Ctx, Ffn, LayerNorm, Linear};

/// Pre-LN decoder layer: causal self-attention, cross-attention to the condition memory, FFN.
struct DecoderLayer {
    ln1: LayerNorm,
    sa: Attention,
    ln2: LayerNorm,
    ca: Attention,
    ln3: LayerNorm,
    ff: Ffn,
}

impl DecoderLayer {
    fn new(e: usize, h: usize, p: f64, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            ln1: LayerNorm::new(e, vb.pp("ln1"))?,
            sa: Attention::new(e, h, p, vb.pp("self_attn"))?,
            ln2: LayerNorm::new(e, vb.pp("ln2"))?,
            ca: Attention::new(e, h, p, vb.pp("cross_attn"))?,
            ln3: LayerNorm::new(e, vb.pp("ln3"))?,
            ff: Ffn::new(e, 4 * e, p, vb.pp("ffn"))?,
        })
    }

    fn forward(&self, x: &Tensor, mem: &Tensor, self_mask: &Tensor, mem_mask: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let h = self.ln1.forward(x)?;
        let x = (x + self.sa.forward(&h, &h, Some(self_mask), ctx)?)?;
        let h = self.ln2.forward(&x)?;
        let x = (&x + self.ca.forward(&h, mem, Some(mem_mask), ctx)?)?;
        let h = self.ln3.forward(&x)?;
        &x + self.ff.forward(&h, ctx)?
    }
}

/// Diffusion Policy's TransformerForDiffusion (time and observations as condition, causal),
/// with the return-to-go as one more always-visible condition token when `with_return`.
pub struct TransformerDenoiser {
    input_emb: Linear,
    pos_emb: Tensor,
    obs_emb: Linear,
    rtg_emb: Option<Linear>,
    cond_pos_emb: Tensor,
    cond_mlp1: Linear,
    cond_mlp2: Linear,
    layers: Vec<DecoderLayer>,
    ln_f: LayerNorm,
    head: Linear,
    n_emb: usize,
    obs_horizon: usize,
    pred_horizon: usize,
}

impl TransformerDenoiser {
    pub fn new(cfg: &PolicyConfig, with_return: bool, vb: VarBuilder) -> Result<Self> {
        let e = cfg.net.n_emb;
        let n_cond = 1 + with_return as usize + cfg.obs_horizon;
        Ok(Self {
            input_emb: linear(cfg.action_dim, e, vb.pp("input_emb"))?,
            pos_emb: vb.get_with_hints((1, cfg.pred_horizon, e), "pos_emb", candle_nn::Init::Randn { mean: 0.0, stdev: 0.02 })?,
            obs_emb: linear(cfg.obs_dim, e, vb.pp("obs_emb"))?,
            rtg_emb: if with_return { Some(linear(1, e, vb.pp("rtg_emb"))?) } else { None },
            cond_pos_emb: vb.get_with_hints((1, n_cond, e), "cond_pos_emb", candle_nn::Init::Randn { mean: 0.0, stdev: 0.02 })?,
            cond_mlp1: linear(e, 4 * e, vb.pp("cond_encoder.0"))?,
            cond_mlp2: linear(4 * e, e, vb.pp("cond_encoder.2"))?,
            layers: (0..cfg.net.n_layer)
                .map(|i| DecoderLayer::new(e, cfg.net.n_head, cfg.net.p_drop_attn, vb.pp(format!("decoder.{i}"))))
                .collect::<Result<_>>()?,
            ln_f: LayerNorm::new(e, vb.pp("ln_f"))?,
            head: linear(e, cfg.action_dim, vb.pp("head"))?,
            n_emb: e,
            obs_horizon: cfg.obs_horizon,
            pred_horizon: cfg.pred_horizon,
        })
    }

    /// ε̂ for noisy actions (B, T_p, A) at steps `k` (B), observations (B, T_o, O) and the
    /// normalized return-to-go (B, 1) when the network takes it.
    pub fn forward(&self, noisy: &Tensor, k: &[f32], obs: &Tensor, rtg: Option<&Tensor>, ctx: &Ctx) -> Result<Tensor> {
        let dev = noisy.device();
        let b = noisy.dim(0)?;
        let x = add_broadcast_param(&self.input_emb.forward(noisy)?, &self.pos_emb)?;
        let mut cond = vec![sinusoidal(k, self.n_emb, dev)?.unsqueeze(1)?];
        let always = if let (Some(emb), Some(r)) = (&self.rtg_emb, rtg) {
            cond.push(emb.forward(&r.reshape((b, 1, 1))?)?);
            2
        } else {
            1
        };
        cond.push(self.obs_emb.forward(obs)?);
        let cond = add_broadcast_param(&Tensor::cat(&cond, 1)?, &self.cond_pos_emb)?;
        let mem = self.cond_mlp2.forward(&mish(&self.cond_mlp1.forward(&cond)?)?)?;
        let tp = self.pred_horizon;
        let tc = always + self.obs_horizon;
        let self_mask = additive_mask(tp, tp, |i, j| j <= i, dev)?;
        // Action step t sees the always-visible tokens and observation i from step i on.
        let mem_mask = additive_mask(tp, tc, |t, s| s < always || t + always >= s, dev)?;
        let mut x = x;
        for l in &self.layers {
            x = l.forward(&x, &mem, &self_mask, &mem_mask, ctx)?;
        }
        self.head.forward(&self.ln_f.forward(&x)?)
    }
}

/// Conv1d → GroupNorm → Mish.
struct ConvBlock {
    conv: Conv1dP,
    norm: GroupNorm,
}

impl ConvBlock {
    fn new(i: usize, o: usize, k: usize, groups: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self { conv: Conv1dP::new(i, o, k, 1, k / 2, vb.pp("conv"))?, norm: candle_nn::group_norm(groups, o, 1e-5, vb.pp("norm"))? })
    }
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        mish(&self.norm.forward(&self.conv.forward(x)?)?)
    }
}

/// Conditional residual block: ConvBlock → FiLM(scale, bias) → ConvBlock, plus a residual.
struct ResBlock {
    b1: ConvBlock,
    b2: ConvBlock,
    film: Linear,
    residual: Option<Conv1dP>,
    out: usize,
}

impl ResBlock {
    fn new(i: usize, o: usize, cond: usize, k: usize, g: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            b1: ConvBlock::new(i, o, k, g, vb.pp("block0"))?,
            b2: ConvBlock::new(o, o, k, g, vb.pp("block1"))?,
            film: linear(cond, 2 * o, vb.pp("film"))?,
            residual: if i != o { Some(Conv1dP::new(i, o, 1, 1, 0, vb.pp("residual"))?) } else { None },
            out: o,
        })
    }
    fn forward(&self, x: &Tensor, cond: &Tensor) -> Result<Tensor> {
        let h = self.b1.forward(x)?;
        let f = self.film.forward(&mish(cond)?)?; // (B, 2C)
        let scale = f.narrow(1, 0, self.out)?.unsqueeze(2)?;
        let bias = f.narrow(1, self.out, self.out)?.unsqueeze(2)?;
        let h = h.broadcast_mul(&scale)?.broadcast_add(&bias)?;
        let h = self.b2.forward(&h)?;
        let r = match &self.residual {
            Some(c) => c.forward(x)?,
            None => x.clone(),
        };
        h + r
    }
}

/// Diffusion Policy's ConditionalUnet1D. Upsampling is nearest ×2 followed by a Conv1d
/// (k = 3) instead of ConvTranspose1d, which has no backward pass in candle.
pub struct Unet1d {
    step_mlp1: Linear,
    step_mlp2: Linear,
    dsed: usize,
    down: Vec<(ResBlock, ResBlock, Option<Conv1dP>)>,
    mid: Vec<ResBlock>,
    up: Vec<(ResBlock, ResBlock, Option<Conv1dP>)>,
    final_block: ConvBlock,
    final_conv: Conv1dP,
}

impl Unet1d {
    pub fn new(cfg: &PolicyConfig, vb: VarBuilder) -> Result<Self> {
        let dsed = cfg.net.n_emb;
        let cond = dsed + cfg.obs_dim * cfg.obs_horizon;
        let (k, g) = (cfg.net.kernel_size, cfg.net.n_groups);
        let dims: Vec<usize> = std::iter::once(cfg.action_dim).chain(cfg.net.down_dims.iter().copied()).collect();
        let levels = cfg.net.down_dims.len();
        let mut down = Vec::new();
        for l in 0..levels {
            let vbl = vb.pp(format!("down.{l}"));
            let last = l + 1 == levels;
            down.push((
                ResBlock::new(dims[l], dims[l + 1], cond, k, g, vbl.pp("res0"))?,
                ResBlock::new(dims[l + 1], dims[l + 1], cond, k, g, vbl.pp("res1"))?,
                if last { None } else { Some(Conv1dP::new(dims[l + 1], dims[l + 1], 3, 2, 1, vbl.pp("downsample"))?) },
            ));
        }
        let deep = *dims.last().unwrap();
        let mid = vec![ResBlock::new(deep, deep, cond, k, g, vb.pp("mid.0"))?, ResBlock::new(deep, deep, cond, k, g, vb.pp("mid.1"))?];
        let mut up = Vec::new();
        for l in (1..levels).rev() {
            let (cin, cout) = (dims[l + 1], dims[l]);
            let vbl = vb.pp(format!("up.{}", levels - 1 - l));
            up.push((
                ResBlock::new(cin * 2, cout, cond, k, g, vbl.pp("res0"))?,
                ResBlock::new(cout, cout, cond, k, g, vbl.pp("res1"))?,
                Some(Conv1dP::new(cout, cout, 3, 1, 1, vbl.pp("upsample"))?),
            ));
        }
        let first = dims[1];
        Ok(Self {
            step_mlp1: linear(dsed, 4 * dsed, vb.pp("step.1"))?,
            step_mlp2: linear(4 * dsed, dsed, vb.pp("step.3"))?,
            dsed,
            down,
            mid,
            up,
            final_block: ConvBlock::new(first, first, k, g, vb.pp("final.0"))?,
            final_conv: Conv1dP::new(first, cfg.action_dim, 1, 1, 0, vb.pp("final.1"))?,
        })
    }

    pub fn forward(&self, noisy: &Tensor, k: &[f32], obs: &Tensor) -> Result<Tensor> {
        let dev = noisy.device();
        let t = self.step_mlp2.forward(&mish(&self.step_mlp1.forward(&sinusoidal(k, self.dsed, dev)?)?)?)?;
        let cond = Tensor::cat(&[t, obs.flatten_from(1)?], 1)?;
        let mut x = noisy.transpose(1, 2)?.contiguous()?; // (B, A, T)
        let mut skips = Vec::new();
        for (r0, r1, ds) in &self.down {
            x = r1.forward(&r0.forward(&x, &cond)?, &cond)?;
            skips.push(x.clone());
            if let Some(d) = ds {
                x = d.forward(&x)?;
            }
        }
        for m in &self.mid {
            x = m.forward(&x, &cond)?;
        }
        // As the reference: each up level joins the next skip (the deepest first), runs two
        // blocks, then upsamples; the first level's skip is not used there either.
        for (r0, r1, us) in &self.up {
            let skip = skips.pop().expect("one skip per up level");
            x = Tensor::cat(&[x, skip], 1)?;
            x = r1.forward(&r0.forward(&x, &cond)?, &cond)?;
            if let Some(u) = us {
                let (bb, c, l) = x.dims3()?;
                x = u.forward(&x.unsqueeze(3)?.broadcast_as((bb, c, l, 2))?.reshape((bb, c, 2 * l))?)?;
            }
        }
        self.final_conv.forward(&self.final_block.forward(&x)?)?.transpose(1, 2)?.contiguous()
    }
}

/// BC: an MLP from the flattened observation window to the action chunk.
pub struct Mlp {
    layers: Vec<Linear>,
    pred_horizon: usize,
    action_dim: usize,
}

impl Mlp {
    pub fn new(cfg: &PolicyConfig, vb: VarBuilder) -> Result<Self> {
        let dims: Vec<usize> = std::iter::once(cfg.obs_dim * cfg.obs_horizon)
            .chain(cfg.net.mlp_hidden.iter().copied())
            .chain(std::iter::once(cfg.pred_horizon * cfg.action_dim))
            .collect();
        let layers = (0..dims.len() - 1).map(|i| linear(dims[i], dims[i + 1], vb.pp(format!("mlp.{i}")))).collect::<Result<_>>()?;
        Ok(Self { layers, pred_horizon: cfg.pred_horizon, action_dim: cfg.action_dim })
    }

    pub fn forward(&self, obs: &Tensor) -> Result<Tensor> {
        let b = obs.dim(0)?;
        let mut x = obs.flatten_from(1)?;
        for (i, l) in self.layers.iter().enumerate() {
            x = l.forward(&x)?;
            if i + 1 < self.layers.len() {
                x = x.relu()?;
            }
        }
        x.reshape((b, self.pred_horizon, self.action_dim))
    }
}

/// A GPT block: pre-LN causal self-attention and an MLP.
struct GptBlock {
    ln1: LayerNorm,
    attn: Attention,
    ln2: LayerNorm,
    ff: Ffn,
}

/// Decision Transformer: (R̂, s, a) tokens per step with a learned timestep embedding,
/// predicting each step's action from its state token (tanh head).
pub struct DecisionTransformer {
    embed_return: Linear,
    embed_state: Linear,
    embed_action: Linear,
    embed_timestep: candle_nn::Embedding,
    ln_in: LayerNorm,
    blocks: Vec<GptBlock>,
    ln_f: LayerNorm,
    predict_action: Linear,
    n_emb: usize,
}

pub const DT_MAX_EPISODE_LEN: usize = 256;

impl DecisionTransformer {
    pub fn new(cfg: &PolicyConfig, vb: VarBuilder) -> Result<Self> {
        let e = cfg.net.n_emb;
        let blocks = (0..cfg.net.n_layer)
            .map(|i| {
                let v = vb.pp(format!("block.{i}"));
                Ok(GptBlock {
                    ln1: LayerNorm::new(e, v.pp("ln1"))?,
                    attn: Attention::new(e, cfg.net.n_head, cfg.net.p_drop_attn, v.pp("attn"))?,
                    ln2: LayerNorm::new(e, v.pp("ln2"))?,
                    ff: Ffn::new(e, 4 * e, cfg.net.p_drop_attn, v.pp("mlp"))?,
                })
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            embed_return: linear(1, e, vb.pp("embed_return"))?,
            embed_state: linear(cfg.obs_dim, e, vb.pp("embed_state"))?,
            embed_action: linear(cfg.action_dim, e, vb.pp("embed_action"))?,
            embed_timestep: candle_nn::embedding(DT_MAX_EPISODE_LEN, e, vb.pp("embed_timestep"))?,
            ln_in: LayerNorm::new(e, vb.pp("ln_in"))?,
            blocks,
            ln_f: LayerNorm::new(e, vb.pp("ln_f"))?,
            predict_action: linear(e, cfg.action_dim, vb.pp("predict_action"))?,
            n_emb: e,
        })
    }

    /// Actions (B, K, A) predicted from returns (B, K, 1), states (B, K, O), actions
    /// (B, K, A), timesteps (B, K) and a validity mask (B, K) of 1 for real steps (left padding).
    pub fn forward(&self, rtg: &Tensor, states: &Tensor, actions: &Tensor, timesteps: &Tensor, valid: &[Vec<bool>], ctx: &Ctx) -> Result<Tensor> {
        let (b, kk, _) = states.dims3()?;
        let dev = states.device();
        let t = self.embed_timestep.forward(timesteps)?; // (B, K, E)
        let r = self.embed_return.forward(rtg)?.add(&t)?;
        let s = self.embed_state.forward(states)?.add(&t)?;
        let a = self.embed_action.forward(actions)?.add(&t)?;
        // Interleave (R_1, s_1, a_1, R_2, ...): stack on a new axis 2, then flatten.
        let x = Tensor::stack(&[r, s, a], 2)?.reshape((b, 3 * kk, self.n_emb))?;
        let mut x = self.ln_in.forward(&x)?;
        // Causal mask plus padding: per batch element, keys at padded steps are hidden.
        let n = 3 * kk;
        let mut m = Vec::with_capacity(b * n * n);
        for vb in valid {
            for i in 0..n {
                for j in 0..n {
                    m.push(if j <= i && vb[j / 3] { 0.0f32 } else { -1e9 });
                }
            }
        }
        let mask = Tensor::from_vec(m, (b, 1, n, n), dev)?;
        for blk in &self.blocks {
            let h = blk.ln1.forward(&x)?;
            x = (&x + blk.attn.forward(&h, &h, Some(&mask), ctx)?)?;
            let h = blk.ln2.forward(&x)?;
            x = (&x + blk.ff.forward(&h, ctx)?)?;
        }
        let x = self.ln_f.forward(&x)?.reshape((b, kk, 3, self.n_emb))?;
        let state_tokens = x.narrow(2, 1, 1)?.squeeze(2)?;
        self.predict_action.forward(&state_tokens)?.tanh()
    }
}

/// Any of the five networks.
pub enum Net {
    Transformer(TransformerDenoiser),
    Unet(Unet1d),
    Mlp(Mlp),
    Dt(DecisionTransformer),
}

impl Net {
    pub fn new(cfg: &PolicyConfig, vb: VarBuilder) -> Result<Self> {
        Ok(match cfg.method {
            Method::Gcad => Net::Transformer(TransformerDenoiser::new(cfg, true, vb)?),
            Method::Dpt => Net::Transformer(TransformerDenoiser::new(cfg, false, vb)?),
            Method::Dpc => Net::Unet(Unet1d::new(cfg, vb)?),
            Method::Bc => Net::Mlp(Mlp::new(cfg, vb)?),
            Method::Dt => Net::Dt(DecisionTransformer::new(cfg, vb)?),
        })
    }

    /// The denoiser's ε̂ (diffusion methods only).
    pub fn denoise(&self, noisy: &Tensor, k: &[f32], obs: &Tensor, rtg: Option<&Tensor>, ctx: &Ctx) -> Result<Tensor> {
        match self {
            Net::Transformer(t) => t.forward(noisy, k, obs, rtg, ctx),
            Net::Unet(u) => u.forward(noisy, k, obs),
            _ => candle_core::bail!("not a diffusion network"),
        }
    }
}

pub use dexdiff_nn::device;
