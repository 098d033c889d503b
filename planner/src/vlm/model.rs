//! The network: a ViT-style vision tower (patch embedding, learned positions, pre-LN encoder
//! blocks), a query transformer (BLIP-2's Q-Former: learned queries that attend to each other
//! and cross-attend to the image features), a projection into the decoder, and a GPT-style
//! causal decoder over `[queries] [BOS] prompt [SEP] answer [EOS]` with an LM head. Built
//! from `dexdiff_nn`'s differentiable blocks (candle's fused ops drop gradients).

use super::config::VlmConfig;
use candle_core::{Device, Module, Result, Tensor, D};
use candle_nn::VarBuilder;
use dexdiff_nn::{add_broadcast_param, additive_mask, linear, Attention, Ctx, Ffn, LayerNorm, Linear};

struct EncoderBlock {
    ln1: LayerNorm,
    attn: Attention,
    ln2: LayerNorm,
    mlp: Ffn,
}

impl EncoderBlock {
    fn new(dim: usize, heads: usize, mlp: usize, p: f64, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            ln1: LayerNorm::new(dim, vb.pp("ln1"))?,
            attn: Attention::new(dim, heads, p, vb.pp("attn"))?,
            ln2: LayerNorm::new(dim, vb.pp("ln2"))?,
            mlp: Ffn::new(dim, mlp, p, vb.pp("mlp"))?,
        })
    }

    fn forward(&self, x: &Tensor, mask: Option<&Tensor>, ctx: &Ctx) -> Result<Tensor> {
        let h = self.ln1.forward(x)?;
        let x = (x + self.attn.forward(&h, &h, mask, ctx)?)?;
        let h = self.ln2.forward(&x)?;
        &x + self.mlp.forward(&h, ctx)?
    }
}

struct QueryBlock {
    ln1: LayerNorm,
    self_attn: Attention,
    ln2: LayerNorm,
    cross_attn: Attention,
    ln3: LayerNorm,
    mlp: Ffn,
}

impl QueryBlock {
    fn new(dim: usize, heads: usize, mlp: usize, p: f64, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            ln1: LayerNorm::new(dim, vb.pp("ln1"))?,
            self_attn: Attention::new(dim, heads, p, vb.pp("self_attn"))?,
            ln2: LayerNorm::new(dim, vb.pp("ln2"))?,
            cross_attn: Attention::new(dim, heads, p, vb.pp("cross_attn"))?,
            ln3: LayerNorm::new(dim, vb.pp("ln3"))?,
            mlp: Ffn::new(dim, mlp, p, vb.pp("mlp"))?,
        })
    }

    fn forward(&self, q: &Tensor, image: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let h = self.ln1.forward(q)?;
        let q = (q + self.self_attn.forward(&h, &h, None, ctx)?)?;
        let h = self.ln2.forward(&q)?;
        let q = (&q + self.cross_attn.forward(&h, image, None, ctx)?)?;
        let h = self.ln3.forward(&q)?;
        &q + self.mlp.forward(&h, ctx)?
    }
}

pub struct VlmNet {
    pub cfg: VlmConfig,
    patch_embed: Linear,
    pos_embed: Tensor,
    vision_blocks: Vec<EncoderBlock>,
    vision_ln: LayerNorm,
    queries: Tensor,
    query_blocks: Vec<QueryBlock>,
    query_ln: LayerNorm,
    projection: Linear,
    tok_embed: candle_nn::Embedding,
    text_pos: Tensor,
    decoder_blocks: Vec<EncoderBlock>,
    decoder_ln: LayerNorm,
    lm_head: Linear,
    vocab: usize,
}

impl VlmNet {
    /// The network on `vb`; with `lora_vb`, LoRA adapters (rank and α from `cfg.lora`) on every
    /// attention projection, their weights from `lora_vb`.
    pub fn new(cfg: &VlmConfig, vocab: usize, vb: VarBuilder, lora_vb: Option<VarBuilder>) -> Result<Self> {
        let v = &cfg.vision;
        let p = cfg.train.dropout;
        let n = cfg.patches();
        let vis = vb.pp("vision");
        let qf = vb.pp("qformer");
        let dec = vb.pp("decoder");
        let init = candle_nn::Init::Randn { mean: 0.0, stdev: 0.02 };
        let mut vision_blocks =
            (0..v.layers).map(|i| EncoderBlock::new(v.dim, v.heads, v.mlp, p, vis.pp(format!("blocks.{i}")))).collect::<Result<Vec<_>>>()?;
        let q = &cfg.query;
        let mut query_blocks = (0..q.layers).map(|i| QueryBlock::new(v.dim, q.heads, q.mlp, p, qf.pp(format!("blocks.{i}")))).collect::<Result<Vec<_>>>()?;
        let d = &cfg.decoder;
        let mut decoder_blocks =
            (0..d.layers).map(|i| EncoderBlock::new(d.dim, d.heads, d.mlp, p, dec.pp(format!("blocks.{i}")))).collect::<Result<Vec<_>>>()?;
        if let (Some(l), Some(lvb)) = (&cfg.lora, lora_vb) {
            for (i, b) in vision_blocks.iter_mut().enumerate() {
                b.attn.add_lora(l.rank, l.alpha, lvb.pp(format!("vision.blocks.{i}.attn")))?;
            }
            for (i, b) in query_blocks.iter_mut().enumerate() {
                b.self_attn.add_lora(l.rank, l.alpha, lvb.pp(format!("qformer.blocks.{i}.self_attn")))?;
                b.cross_attn.add_lora(l.rank, l.alpha, lvb.pp(format!("qformer.blocks.{i}.cross_attn")))?;
            }
            for (i, b) in decoder_blocks.iter_mut().enumerate() {
                b.attn.add_lora(l.rank, l.alpha, lvb.pp(format!("decoder.blocks.{i}.attn")))?;
            }
        }
        Ok(Self {
            cfg: cfg.clone(),
            patch_embed: linear(3 * v.patch * v.patch, v.dim, vis.pp("patch_embed"))?,
            pos_embed: vis.get_with_hints((1, n, v.dim), "pos_embed", init)?,
            vision_blocks,
            vision_ln: LayerNorm::new(v.dim, vis.pp("ln"))?,
            queries: qf.get_with_hints((1, q.queries, v.dim), "queries", init)?,
            query_blocks,
            query_ln: LayerNorm::new(v.dim, qf.pp("ln"))?,
            projection: linear(v.dim, d.dim, vb.pp("projection"))?,
            tok_embed: candle_nn::embedding(vocab, d.dim, dec.pp("tok_embed"))?,
            text_pos: dec.get_with_hints((1, q.queries + d.max_text, d.dim), "pos_embed", init)?,
            decoder_blocks,
            decoder_ln: LayerNorm::new(d.dim, dec.pp("ln"))?,
            lm_head: linear(d.dim, vocab, dec.pp("lm_head"))?,
            vocab,
        })
    }

    pub fn vocab(&self) -> usize {
        self.vocab
    }

    /// Images (B, 3, S, S) in [-1, 1] → the query tokens in the decoder's width (B, Q, E).
    pub fn encode_image(&self, images: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let (b, c, s, _) = images.dims4()?;
        let p = self.cfg.vision.patch;
        let g = s / p;
        // (B, C, g, p, g, p) → (B, g, g, C, p, p): row-major patches, each C·p·p long.
        let patches = images.reshape((b, c, g, p, g, p))?.permute((0, 2, 4, 1, 3, 5))?.contiguous()?.reshape((b, g * g, c * p * p))?;
        let mut x = add_broadcast_param(&self.patch_embed.forward(&patches)?, &self.pos_embed)?;
        for blk in &self.vision_blocks {
            x = blk.forward(&x, None, ctx)?;
        }
        let feats = self.vision_ln.forward(&x)?;
        let zeros = Tensor::zeros((b, self.cfg.query.queries, self.cfg.vision.dim), feats.dtype(), feats.device())?;
        let mut q = add_broadcast_param(&zeros, &self.queries)?;
        for blk in &self.query_blocks {
            q = blk.forward(&q, &feats, ctx)?;
        }
        self.projection.forward(&self.query_ln.forward(&q)?)
    }

    /// Logits (B, T, V) for the text tokens (B, T) after the query tokens (B, Q, E): position
    /// t's logits predict token t+1. The queries see each other; text is causal.
    pub fn logits(&self, prefix: &Tensor, tokens: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let (b, nq, _) = prefix.dims3()?;
        let t = tokens.dim(1)?;
        let emb = self.tok_embed.forward(tokens)?;
        let x = Tensor::cat(&[prefix, &emb], 1)?;
        let pos = self.text_pos.narrow(1, 0, nq + t)?;
        let mut x = add_broadcast_param(&x, &pos.contiguous()?)?;
        let mask = additive_mask(nq + t, nq + t, |i, j| j <= i || (i < nq && j < nq), x.device())?;
        for blk in &self.decoder_blocks {
            x = blk.forward(&x, Some(&mask), ctx)?;
        }
        let h = self.decoder_ln.forward(&x.narrow(1, nq, t)?)?;
        self.lm_head.forward(&h)?.reshape((b, t, self.vocab))
    }

    /// Mean next-token cross-entropy over the scored positions.
    pub fn loss(&self, images: &Tensor, tokens: &Tensor, scored: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let t = tokens.dim(1)?;
        let prefix = self.encode_image(images, ctx)?;
        let inputs = tokens.narrow(1, 0, t - 1)?;
        let targets = tokens.narrow(1, 1, t - 1)?;
        let logp = candle_nn::ops::log_softmax(&self.logits(&prefix, &inputs, ctx)?, D::Minus1)?;
        let onehot = one_hot(&targets, self.vocab, images.device())?;
        let w = scored.narrow(1, 0, t - 1)?;
        let nll = (logp * onehot)?.sum(D::Minus1)?.neg()?;
        let count = w.sum_all()?.to_scalar::<f32>()?.max(1.0) as f64;
        (nll * w)?.sum_all()? / count
    }
}

fn one_hot(ids: &Tensor, vocab: usize, dev: &Device) -> Result<Tensor> {
    let v: Vec<u32> = ids.flatten_all()?.to_vec1()?;
    let mut out = vec![0f32; v.len() * vocab];
    for (i, &id) in v.iter().enumerate() {
        out[i * vocab + id as usize] = 1.0;
    }
    let mut shape = ids.dims().to_vec();
    shape.push(vocab);
    Tensor::from_vec(out, shape, dev)
}
