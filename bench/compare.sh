#!/usr/bin/env bash
# Side-by-side: GCAD (cpu preset) in candle vs the same network in PyTorch on this CPU, in
# one run. Needs a built studio (scripts/quickstart.sh) and PyTorch in .deps/bench-venv:
#   python3 -m venv .deps/bench-venv && .deps/bench-venv/bin/pip install torch==2.15.0 numpy
# (PyPI's Linux torch wheel pulls its CUDA libraries, about 4 GB, even for CPU use.)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ours=$(./target/release/studio --headless --json bench policy --method gcad --reps 20 --train-steps 30)
batch=$(python3 -c 'import json,sys; print(json.loads(sys.argv[1])["batch_size"])' "$ours")
theirs=$(.deps/bench-venv/bin/python bench/torch_gcad.py 20 30 "$batch")
python3 - "$ours" "$theirs" <<'PY'
import json, sys
o, t = json.loads(sys.argv[1]), json.loads(sys.argv[2])
print(f"GCAD cpu preset: candle {o['parameters']} parameters, PyTorch {t['torch']} {t['parameters']} parameters")
print("| what | threads | candle (ours) | PyTorch |")
print("|---|---|---|---|")
tl = {(s, n, th): ms for s, n, th, ms in t["latency"]}
for s, n, th, ms in o["latency"]:
    print(f"| inference per chunk, {s} {n} steps | {th} | {ms:.2f} ms | {tl[(s, n, th)]:.2f} ms |")
tt = dict((th, v) for th, v in t["training"])
for th, v in o["training"]:
    print(f"| training samples/s, batch {o['batch_size']} | {th} | {v:.0f} | {tt[th]:.0f} |")
for th, v in o.get("data_parallel", []):
    print(f"| training samples/s, batch {o['batch_size']}, data-parallel (ours only) | {th} | {v:.0f} | (intra-op above) |")
PY
