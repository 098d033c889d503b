"""PyTorch twin of DexDiff's GCAD denoiser (same layout and sizes as `policy/src/models.rs`,
cpu preset by default), timed the way `studio --headless bench policy` times ours:
inference latency per action chunk (DDPM 100 steps, DDIM 10 steps, batch 1) and training
samples/s (batch from argv[3], default 64, forward + backward + AdamW), on 1 and 2 threads. Prints one JSON line.

Run through bench/compare.sh, which puts both side by side."""
import json
import math
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

OBS, ACT, TO, TP, STEPS = 28, 6, 2, 8, 100


def sinusoidal(k, dim):
    half = dim // 2
    scale = math.log(10000) / (half - 1)
    f = torch.exp(torch.arange(half) * -scale)
    a = k[:, None].float() * f[None]
    return torch.cat([a.sin(), a.cos()], -1)


class Gcad(nn.Module):
    def __init__(self, e=64, layers=2, heads=4):
        super().__init__()
        self.e = e
        self.input_emb = nn.Linear(ACT, e)
        self.pos_emb = nn.Parameter(torch.randn(1, TP, e) * 0.02)
        self.obs_emb = nn.Linear(OBS, e)
        self.rtg_emb = nn.Linear(1, e)
        self.cond_pos_emb = nn.Parameter(torch.randn(1, 2 + TO, e) * 0.02)
        self.cond = nn.Sequential(nn.Linear(e, 4 * e), nn.Mish(), nn.Linear(4 * e, e))
        layer = nn.TransformerDecoderLayer(e, heads, 4 * e, dropout=0.0, activation="gelu", batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, layers)
        self.ln_f = nn.LayerNorm(e)
        self.head = nn.Linear(e, ACT)
        tc = 2 + TO
        self.register_buffer("self_mask", torch.triu(torch.full((TP, TP), float("-inf")), 1))
        m = torch.full((TP, tc), float("-inf"))
        for t in range(TP):
            for s in range(tc):
                if s < 2 or t + 2 >= s:
                    m[t, s] = 0.0
        self.register_buffer("mem_mask", m)

    def forward(self, noisy, k, obs, rtg):
        x = self.input_emb(noisy) + self.pos_emb
        cond = torch.cat([sinusoidal(k, self.e)[:, None], self.rtg_emb(rtg[:, None]), self.obs_emb(obs)], 1) + self.cond_pos_emb
        mem = self.cond(cond)
        x = self.decoder(x, mem, tgt_mask=self.self_mask, memory_mask=self.mem_mask)
        return self.head(self.ln_f(x))


def schedule():
    f = lambda t: math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2
    betas = [min(1 - f((i + 1) / STEPS) / f(i / STEPS), 0.999) for i in range(STEPS)]
    ab, acc = [], 1.0
    for b in betas:
        acc *= 1 - b
        ab.append(acc)
    return betas, ab


def sample(model, obs, rtg, n_steps, ddim):
    betas, ab = schedule()
    x = torch.randn(1, TP, ACT)
    ts = list(range(STEPS))[::-1] if not ddim else [i * (STEPS // n_steps) for i in range(n_steps)][::-1]
    for i, k in enumerate(ts):
        eps = model(x, torch.tensor([k]), obs, rtg)
        a = ab[k]
        x0 = ((x - math.sqrt(1 - a) * eps) / math.sqrt(a)).clamp(-1, 1)
        if ddim:
            ap = ab[ts[i + 1]] if i + 1 < len(ts) else 1.0
            e = (x - math.sqrt(a) * x0) / math.sqrt(1 - a)
            x = math.sqrt(ap) * x0 + math.sqrt(1 - ap) * e
        else:
            ap = ab[k - 1] if k > 0 else 1.0
            mean = math.sqrt(ap) * betas[k] / (1 - a) * x0 + math.sqrt(1 - betas[k]) * (1 - ap) / (1 - a) * x
            x = mean + (math.sqrt((1 - ap) / (1 - a) * betas[k]) * torch.randn_like(x) if k > 0 else 0)
    return x


def main():
    reps = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    train_steps = int(sys.argv[2]) if len(sys.argv) > 2 else 30
    batch = int(sys.argv[3]) if len(sys.argv) > 3 else 64
    torch.manual_seed(0)
    out = {"torch": torch.__version__, "latency": [], "training": []}
    model = Gcad()
    out["parameters"] = sum(p.numel() for p in model.parameters())
    opt = torch.optim.AdamW(model.parameters(), lr=3e-4, betas=(0.9, 0.95), weight_decay=1e-3)
    _, ab = schedule()
    ab = torch.tensor(ab)
    for threads in (1, 2):
        torch.set_num_threads(threads)
        model.train()
        for i in range(train_steps + 3):
            if i == 3:
                t0 = time.perf_counter()
            a = torch.rand(batch, TP, ACT) * 2 - 1
            o = torch.rand(batch, TO, OBS) * 2 - 1
            r = torch.rand(batch, 1) * 2 - 1
            k = torch.randint(0, STEPS, (batch,))
            eps = torch.randn_like(a)
            c = ab[k][:, None, None]
            loss = F.mse_loss(model(c.sqrt() * a + (1 - c).sqrt() * eps, k, o, r), eps)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
        out["training"].append([threads, batch * train_steps / (time.perf_counter() - t0)])
        model.eval()
        with torch.no_grad():
            o = torch.zeros(1, TO, OBS)
            r = torch.zeros(1, 1)
            for name, n, ddim in (("ddpm", 100, False), ("ddim", 10, True)):
                sample(model, o, r, n, ddim)
                t0 = time.perf_counter()
                for _ in range(reps):
                    sample(model, o, r, n, ddim)
                out["latency"].append([name, n, threads, (time.perf_counter() - t0) * 1e3 / reps])
    print(json.dumps(out))


if __name__ == "__main__":
    main()
