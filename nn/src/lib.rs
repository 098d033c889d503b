//! Building blocks written from differentiable primitives. candle 0.11's fused LayerNorm,
//! softmax_last_dim, rms_norm and SDPA have no backward pass (they silently cut the
//! gradient), so none of them is used here; the policy's and the planner's
//! `every_parameter_gets_a_gradient` tests guard it. Shared by the policy and the planner.

pub mod checkpoint;
pub mod optim;

use candle_core::{Device, Module, Result, Tensor, D};
use candle_nn::VarBuilder;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::cell::RefCell;

/// Forward-pass context: training mode and the seeded RNG dropout draws from.
pub struct Ctx {
    pub train: bool,
    pub rng: RefCell<ChaCha8Rng>,
}

impl Ctx {
    pub fn eval() -> Self {
        use rand::SeedableRng;
        Self { train: false, rng: RefCell::new(ChaCha8Rng::seed_from_u64(0)) }
    }

    pub fn train(seed: u64) -> Self {
        use rand::SeedableRng;
        Self { train: true, rng: RefCell::new(ChaCha8Rng::seed_from_u64(seed)) }
    }

    /// Inverted dropout with a mask from the context's RNG (reproducible, unlike candle's).
    pub fn dropout(&self, x: &Tensor, p: f64) -> Result<Tensor> {
        if !self.train || p <= 0.0 {
            return Ok(x.clone());
        }
        let n = x.elem_count();
        let scale = (1.0 / (1.0 - p)) as f32;
        let mut rng = self.rng.borrow_mut();
        let mask: Vec<f32> = (0..n).map(|_| if rng.gen::<f64>() >= p { scale } else { 0.0 }).collect();
        let mask = Tensor::from_vec(mask, x.shape(), x.device())?;
        x.mul(&mask)
    }
}

/// The device to train and run on: the first CUDA GPU when built with `cuda` and one is
/// present, else the CPU.
pub fn device() -> Device {
    #[cfg(feature = "cuda")]
    if let Ok(d) = Device::new_cuda(0) {
        return d;
    }
    Device::Cpu
}

/// Below this many rows the matmul-folded forms (see [`Linear`]) cost more than they save.
const SMALL_ROWS: usize = 64;

/// LayerNorm from mean/variance primitives (differentiable).
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
}

impl LayerNorm {
    pub fn new(dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self { weight: vb.get_with_hints(dim, "weight", candle_nn::Init::Const(1.0))?, bias: vb.get_with_hints(dim, "bias", candle_nn::Init::Const(0.0))? })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mean = x.mean_keepdim(D::Minus1)?;
        let xc = x.broadcast_sub(&mean)?;
        let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
        let xn = xc.broadcast_div(&(var + 1e-5)?.sqrt()?)?;
        // The affine part as one matmul, [x̂, 1] @ [diag(w); b], so its gradients come from a
        // matmul rather than from sums over the leading dims (slow in candle's CPU backend).
        let dims = x.dims().to_vec();
        let e = *dims.last().unwrap();
        let n = x.elem_count() / e;
        if n <= SMALL_ROWS {
            return xn.broadcast_mul(&self.weight)?.broadcast_add(&self.bias);
        }
        let eye = Tensor::eye(e, x.dtype(), x.device())?;
        let wa = Tensor::cat(&[&eye.broadcast_mul(&self.weight.unsqueeze(0)?)?, &self.bias.unsqueeze(0)?], 0)?;
        let ones = Tensor::ones((n, 1), x.dtype(), x.device())?;
        Tensor::cat(&[&xn.reshape((n, e))?, &ones], 1)?.matmul(&wa)?.reshape(dims)
    }
}

/// `x + p` for a parameter `p` of shape (1, T, E) broadcast over the batch, written as a
/// matmul with a column of ones so that p's gradient is a matmul too.
pub fn add_broadcast_param(x: &Tensor, p: &Tensor) -> Result<Tensor> {
    let b = x.dim(0)?;
    let ones = Tensor::ones((b, 1), x.dtype(), x.device())?;
    let rest: usize = p.elem_count();
    x + ones.matmul(&p.reshape((1, rest))?)?.reshape(x.shape())?
}

/// A linear layer whose bias rides inside the matmul (`[x, 1] @ [Wᵀ; b]`). Same parameters
/// as candle's `Linear` (weight (out, in), bias (out)), but the bias gradient comes out of the
/// matmul: candle computes it otherwise as a sum over the leading dims, which on the CPU costs
/// more than the whole matmul at our sizes.
pub struct Linear {
    weight: Tensor,
    bias: Tensor,
    lora: Option<Lora>,
}

/// A LoRA adapter (Hu et al. 2021): `y += (α/r)·B·A·x` with A (r, in) and B (out, r); B starts
/// at zero so an adapted model starts as the base model.
struct Lora {
    a: Tensor,
    b: Tensor,
    scale: f64,
}

impl Linear {
    /// Attaches a rank-`rank` LoRA adapter whose A and B come from `vb` (`lora_a`, `lora_b`):
    /// give `vb` a separate VarMap to train only the adapters.
    pub fn add_lora(&mut self, rank: usize, alpha: f64, vb: VarBuilder) -> Result<()> {
        let (o, i) = self.weight.dims2()?;
        let bound = 1.0 / (i as f64).sqrt();
        let a = vb.get_with_hints((rank, i), "lora_a", candle_nn::Init::Uniform { lo: -bound, up: bound })?;
        let b = vb.get_with_hints((o, rank), "lora_b", candle_nn::Init::Const(0.0))?;
        self.lora = Some(Lora { a, b, scale: alpha / rank as f64 });
        Ok(())
    }

    /// The weight with the adapter folded in (W + (α/r)·B·A), for exporting a merged model.
    pub fn merged_weight(&self) -> Result<Tensor> {
        match &self.lora {
            None => Ok(self.weight.clone()),
            Some(l) => self.weight.clone() + (l.b.matmul(&l.a)? * l.scale)?,
        }
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.forward_base(x)?;
        match &self.lora {
            None => Ok(y),
            Some(l) => {
                let dims = x.dims().to_vec();
                let i = *dims.last().unwrap();
                let x2 = x.reshape((x.elem_count() / i, i))?;
                let d = (x2.matmul(&l.a.t()?)?.matmul(&l.b.t()?)? * l.scale)?;
                let shape = y.shape().clone();
                y + d.reshape(shape)?
            }
        }
    }

    fn forward_base(&self, x: &Tensor) -> Result<Tensor> {
        let dims = x.dims().to_vec();
        let i = *dims.last().unwrap();
        let n = x.elem_count() / i;
        let x2 = x.reshape((n, i))?;
        if n <= SMALL_ROWS {
            // Inference-sized inputs: the plain form is cheaper.
            let mut out = dims;
            *out.last_mut().unwrap() = self.weight.dim(0)?;
            return x2.matmul(&self.weight.t()?)?.broadcast_add(&self.bias)?.reshape(out);
        }
        let ones = Tensor::ones((n, 1), x.dtype(), x.device())?;
        let xa = Tensor::cat(&[&x2, &ones], 1)?;
        let wa = Tensor::cat(&[&self.weight.t()?, &self.bias.unsqueeze(0)?], 0)?;
        let y = xa.matmul(&wa)?;
        let mut out = dims;
        *out.last_mut().unwrap() = self.weight.dim(0)?;
        y.reshape(out)
    }
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Linear::forward(self, x)
    }
}

pub fn linear(i: usize, o: usize, vb: VarBuilder) -> Result<Linear> {
    let b = 1.0 / (i as f64).sqrt();
    Ok(Linear {
        weight: vb.get_with_hints((o, i), "weight", candle_nn::Init::Uniform { lo: -b, up: b })?,
        bias: vb.get_with_hints(o, "bias", candle_nn::Init::Uniform { lo: -b, up: b })?,
        lora: None,
    })
}

/// Multi-head attention with an optional additive mask (T_q × T_k), softmax built from
/// primitives.
pub struct Attention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    heads: usize,
    p_drop: f64,
}

impl Attention {
    pub fn new(dim: usize, heads: usize, p_drop: f64, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            q: linear(dim, dim, vb.pp("q"))?,
            k: linear(dim, dim, vb.pp("k"))?,
            v: linear(dim, dim, vb.pp("v"))?,
            o: linear(dim, dim, vb.pp("o"))?,
            heads,
            p_drop,
        })
    }

    /// LoRA adapters on the four projections, under `vb`'s `q`, `k`, `v`, `o`.
    pub fn add_lora(&mut self, rank: usize, alpha: f64, vb: VarBuilder) -> Result<()> {
        self.q.add_lora(rank, alpha, vb.pp("q"))?;
        self.k.add_lora(rank, alpha, vb.pp("k"))?;
        self.v.add_lora(rank, alpha, vb.pp("v"))?;
        self.o.add_lora(rank, alpha, vb.pp("o"))
    }

    pub fn forward(&self, xq: &Tensor, xkv: &Tensor, mask: Option<&Tensor>, ctx: &Ctx) -> Result<Tensor> {
        let (b, tq, e) = xq.dims3()?;
        let tk = xkv.dim(1)?;
        let h = self.heads;
        let dh = e / h;
        let split = |x: Tensor, t: usize| x.reshape((b, t, h, dh))?.transpose(1, 2)?.contiguous();
        let q = split(self.q.forward(xq)?, tq)?;
        let k = split(self.k.forward(xkv)?, tk)?;
        let v = split(self.v.forward(xkv)?, tk)?;
        let mut att = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? * (1.0 / (dh as f64).sqrt()))?;
        if let Some(m) = mask {
            att = att.broadcast_add(m)?;
        }
        let att = ctx.dropout(&candle_nn::ops::softmax(&att, D::Minus1)?, self.p_drop)?;
        let y = att.matmul(&v)?.transpose(1, 2)?.contiguous()?.reshape((b, tq, e))?;
        self.o.forward(&y)
    }
}

/// Two-layer MLP with GELU (erf form, as PyTorch's default).
pub struct Ffn {
    a: Linear,
    b: Linear,
    p_drop: f64,
}

impl Ffn {
    pub fn new(dim: usize, hidden: usize, p_drop: f64, vb: VarBuilder) -> Result<Self> {
        Ok(Self { a: linear(dim, hidden, vb.pp("fc1"))?, b: linear(hidden, dim, vb.pp("fc2"))?, p_drop })
    }

    pub fn forward(&self, x: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let h = ctx.dropout(&self.a.forward(x)?.gelu_erf()?, self.p_drop)?;
        self.b.forward(&h)
    }
}

/// Sinusoidal embedding of (possibly fractional) diffusion steps: (B,) → (B, dim).
pub fn sinusoidal(steps: &[f32], dim: usize, device: &Device) -> Result<Tensor> {
    let half = dim / 2;
    let scale = (10000f64).ln() / (half as f64 - 1.0).max(1.0);
    let mut v = Vec::with_capacity(steps.len() * dim);
    for &s in steps {
        for i in 0..half {
            v.push((s as f64 * (-(i as f64) * scale).exp()).sin() as f32);
        }
        for i in 0..half {
            v.push((s as f64 * (-(i as f64) * scale).exp()).cos() as f32);
        }
    }
    Tensor::from_vec(v, (steps.len(), dim), device)
}

/// An additive mask: 0 where allowed, a large negative number where not (not −∞, so a row
/// with nothing allowed stays finite).
pub fn additive_mask(rows: usize, cols: usize, allowed: impl Fn(usize, usize) -> bool, device: &Device) -> Result<Tensor> {
    let v: Vec<f32> = (0..rows * cols).map(|i| if allowed(i / cols, i % cols) { 0.0 } else { -1e9 }).collect();
    Tensor::from_vec(v, (rows, cols), device)
}

pub fn mish(x: &Tensor) -> Result<Tensor> {
    candle_nn::ops::mish(x)
}

/// Conv1d as unfold + matmul. candle 0.11.1's own conv1d computes a wrong gradient for its
/// kernel (checked against finite differences: `tests::conv1d_kernel_gradient_is_right`),
/// so the U-Net uses this one, built from ops whose gradients are right. Weights are laid
/// out as PyTorch's (out, in, k).
pub struct Conv1dP {
    weight: Tensor,
    bias: Tensor,
    k: usize,
    stride: usize,
    padding: usize,
}

impl Conv1dP {
    pub fn new(cin: usize, cout: usize, k: usize, stride: usize, padding: usize, vb: VarBuilder) -> Result<Self> {
        let b = 1.0 / ((cin * k) as f64).sqrt();
        Ok(Self {
            weight: vb.get_with_hints((cout, cin, k), "weight", candle_nn::Init::Uniform { lo: -b, up: b })?,
            bias: vb.get_with_hints(cout, "bias", candle_nn::Init::Const(0.0))?,
            k,
            stride,
            padding,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, l) = x.dims3()?;
        let x = if self.padding > 0 {
            let z = Tensor::zeros((b, c, self.padding), x.dtype(), x.device())?;
            Tensor::cat(&[&z, x, &z], 2)?
        } else {
            x.clone()
        };
        let lp = l + 2 * self.padding;
        let lout = (lp - self.k) / self.stride + 1;
        let mut cols = Vec::with_capacity(self.k);
        for j in 0..self.k {
            let s = x.narrow(2, j, (lout - 1) * self.stride + 1)?;
            let s = if self.stride > 1 {
                let idx: Vec<u32> = (0..lout).map(|i| (i * self.stride) as u32).collect();
                s.contiguous()?.index_select(&Tensor::from_vec(idx, lout, x.device())?, 2)?
            } else {
                s
            };
            cols.push(s);
        }
        // (B, C, k, L_out) → (B, L_out, C·k)
        let u = Tensor::stack(&cols, 2)?.permute((0, 3, 1, 2))?.contiguous()?.reshape((b * lout, c * self.k))?;
        let cout = self.weight.dim(0)?;
        let w = self.weight.reshape((cout, c * self.k))?;
        let y = u.matmul(&w.t()?)?.reshape((b, lout, cout))?.transpose(1, 2)?;
        y.broadcast_add(&self.bias.reshape((1, cout, 1))?)?.contiguous()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Var};

    fn numeric_grad(f: &dyn Fn(&Tensor) -> Result<f32>, w: &[f32], shape: &[usize], i: usize) -> f32 {
        let (mut p, mut m) = (w.to_vec(), w.to_vec());
        p[i] += 1e-2;
        m[i] -= 1e-2;
        let dev = Device::Cpu;
        (f(&Tensor::from_vec(p, shape, &dev).unwrap()).unwrap() - f(&Tensor::from_vec(m, shape, &dev).unwrap()).unwrap()) / 2e-2
    }

    #[test]
    fn conv1d_kernel_gradient_is_right() {
        let dev = Device::Cpu;
        let x = Tensor::from_vec((0..24).map(|i| ((i * 7 % 11) as f32 - 5.0) / 5.0).collect::<Vec<_>>(), (2, 3, 4), &dev).unwrap();
        for (stride, padding) in [(1, 1), (2, 1), (1, 0)] {
            let vm = candle_nn::VarMap::new();
            let conv = Conv1dP::new(3, 5, 3, stride, padding, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
            let loss = conv.forward(&x).unwrap().sqr().unwrap().sum_all().unwrap();
            let grads = loss.backward().unwrap();
            let wvar: Var = vm.data().lock().unwrap()["weight"].clone();
            let w: Vec<f32> = wvar.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
            let g: Vec<f32> = grads.get(wvar.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            let f = |wt: &Tensor| -> Result<f32> {
                // Same conv with the kernel replaced; the bias is zero.
                let c = Conv1dP { weight: wt.clone(), bias: Tensor::zeros(5, DType::F32, &dev)?, k: 3, stride, padding };
                c.forward(&x)?.sqr()?.sum_all()?.to_scalar::<f32>()
            };
            for i in [0, 7, 20, 44] {
                let n = numeric_grad(&f, &w, &[5, 3, 3], i);
                assert!((g[i] - n).abs() < 2e-2 * (1.0 + n.abs()), "stride {stride} pad {padding} w[{i}]: {} vs {n}", g[i]);
            }
            // And the forward agrees with candle's conv1d.
            let reference = x.conv1d(&wvar.as_tensor().clone(), padding, stride, 1, 1).unwrap();
            let ours =
                Conv1dP { weight: wvar.as_tensor().clone(), bias: Tensor::zeros(5, DType::F32, &dev).unwrap(), k: 3, stride, padding }.forward(&x).unwrap();
            let d = (reference - ours).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(d < 1e-5, "forward differs by {d}");
        }
    }
}
