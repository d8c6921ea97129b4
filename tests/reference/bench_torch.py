#!/usr/bin/python3
"""Time the PyTorch fp32 reference decoder, per stage and end to end, on random inputs.

usage:
  env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE \\
      /usr/bin/python3 tests/reference/bench_torch.py --config CFG.json --rig RIG.json \\
      [--threads 1 2] [--repeats N] [--json OUT.json]

OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE must be unset: as set on this machine they make
OpenBLAS pick a slower GEMM kernel (about half the speed). The script removes both from its own
environment before torch is imported (perf_env.py), so running it without `env -u` gives the
same numbers; the `env -u` form above states the requirement explicitly.

Stages (median over --repeats, after one warm-up run, per thread count):
  pos_enc      the token PE MLP (input_ray_encoding) over all tokens, and the query PE
               (Fourier encoding of the query points + output_det_encoding)
  projections  every input and output projection of self- and cross-attention, including the
               K and V projections of all tokens, in every layer
  attention    scaled dot product + (masked) softmax + weighted sum of values, self and cross
  ffn          both FFN linears and the ReLU
  norms        residual adds, positional adds (x + query_pos, memory + key_pos), LayerNorms
  heads        class and box heads of every layer and the reference correction
  end_to_end   the nn module forward (VEDetHead.forward: PE, decoder, heads) in one call
The per-stage pass decomposes nn.MultiheadAttention by hand with F.linear (the packed
in_proj_weight rows q, k, v and out_proj) and torch.matmul + torch.softmax (torch 1.13 has no
F.scaled_dot_product_attention), on the module's own weights; it is checked against the module
output before timing. The float64 geometry and Fourier encoding of the tokens (computed once
per rig) is timed separately as setup and is not part of end_to_end.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import perf_env  # noqa: E402,F401  (removes the OpenBLAS variables before torch loads)

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections import defaultdict  # noqa: E402
from contextlib import contextmanager  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

import vedet_ref as ref  # noqa: E402

STAGES = ["pos_enc", "projections", "attention", "ffn", "norms", "heads"]


class Timer:
    def __init__(self):
        self.ms = defaultdict(float)

    @contextmanager
    def __call__(self, stage):
        t0 = time.perf_counter()
        yield
        self.ms[stage] += (time.perf_counter() - t0) * 1e3


def attention(q, k, v, num_heads, mask=None):
    """softmax(q k^T / sqrt(d) [masked]) v per head; q [M, C], k, v [N, C] -> [M, C]."""
    M, C = q.shape
    d = C // num_heads
    q = (q / math.sqrt(d)).view(M, num_heads, d).transpose(0, 1)
    k = k.view(-1, num_heads, d).transpose(0, 1)
    v = v.view(-1, num_heads, d).transpose(0, 1)
    s = torch.matmul(q, k.transpose(1, 2))
    if mask is not None:
        s.masked_fill_(mask[None, None, :], float("-inf"))
    return torch.matmul(torch.softmax(s, dim=-1), v).transpose(0, 1).reshape(M, C)


@torch.no_grad()
def staged_forward(head, cfg, memory, enc, mask, mean_dt, T):
    C, h = cfg["embed_dims"], cfg["num_heads"]
    with T("pos_enc.tokens"):
        key_pos = head.input_ray_encoding(enc)
    with T("pos_enc.queries"):
        query_pos = head.query_pos()
    with T("norms"):
        key = memory + key_pos
    decoder = head.det_transformer.det_decoders
    x = torch.zeros_like(query_pos)
    outs = []
    for layer in decoder.layers:
        # self-attention
        mha = layer.attentions[0].attn
        W, b = mha.in_proj_weight, mha.in_proj_bias
        with T("norms"):
            qk = x + query_pos
        with T("projections.self"):
            q = F.linear(qk, W[:C], b[:C])
            k = F.linear(qk, W[C:2 * C], b[C:2 * C])
            v = F.linear(x, W[2 * C:], b[2 * C:])
        with T("attention.self"):
            a = attention(q, k, v, h)
        with T("projections.self"):
            a = F.linear(a, mha.out_proj.weight, mha.out_proj.bias)
        with T("norms"):
            x = layer.norms[0](x + a)
        # cross-attention
        mha = layer.attentions[1].attn
        W, b = mha.in_proj_weight, mha.in_proj_bias
        with T("norms"):
            qx = x + query_pos
        with T("projections.cross_q_out"):
            q = F.linear(qx, W[:C], b[:C])
        with T("projections.cross_kv_tokens"):
            k = F.linear(key, W[C:2 * C], b[C:2 * C])
            v = F.linear(memory, W[2 * C:], b[2 * C:])
        with T("attention.cross"):
            a = attention(q, k, v, h, mask)
        with T("projections.cross_q_out"):
            a = F.linear(a, mha.out_proj.weight, mha.out_proj.bias)
        with T("norms"):
            x = layer.norms[1](x + a)
        # FFN
        with T("ffn"):
            f = layer.ffns[0](x)
        with T("norms"):
            x = layer.norms[2](x + f)
            outs.append(decoder.post_norm(x))
    with T("heads"):
        cls = torch.stack([head.cls_branch[l](o) for l, o in enumerate(outs)])
        reg = torch.stack([head.reg_branch[l](o) for l, o in enumerate(outs)])
        box = ref.correct_boxes(reg, head.query_points, cfg["pc_range"], mean_dt)
    return torch.stack(outs), cls, box


def bench(head, cfg, inputs, threads, repeats):
    torch.set_num_threads(threads)
    args = (inputs["memory"], inputs["token_encoding"], inputs["key_padding_mask"])
    with torch.no_grad():
        head(*args)                                                  # warm-up
        staged_forward(head, cfg, *args, inputs["mean_dt"], Timer())
    runs = defaultdict(list)
    for _ in range(repeats):
        T = Timer()
        staged_forward(head, cfg, *args, inputs["mean_dt"], T)
        for stage in STAGES:
            runs[stage].append(sum(ms for name, ms in T.ms.items() if name.split(".")[0] == stage))
        for name, ms in T.ms.items():
            if "." in name:
                runs[name].append(ms)
        runs["sum_of_stages"].append(sum(T.ms.values()))
        t0 = time.perf_counter()
        with torch.no_grad():
            head(*args)
        runs["end_to_end"].append((time.perf_counter() - t0) * 1e3)
    return {k: statistics.median(v) for k, v in runs.items()}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True)
    p.add_argument("--rig", required=True)
    p.add_argument("--threads", type=int, nargs="+", default=[1, os.cpu_count()])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", help="write the results here")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)

    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    cfg = ref.load_config(a.config)
    rig = ref.Rig(a.rig)
    H, W = rig.feature_size(cfg)
    shape = (rig.num_cameras, cfg["embed_dims"], H, W)
    features = rng.standard_normal(shape, dtype=np.float32)
    prev = motion = None
    if cfg["frames"] == 2:
        prev = rng.standard_normal(shape, dtype=np.float32)
        T = np.eye(4)
        T[:3, 3] = [-2.0, 0.1, 0.0]
        motion = {"cur_from_past": T.tolist(), "dt": 0.5}
    t0 = time.perf_counter()
    inputs = ref.decoder_inputs(cfg, rig, features, prev, motion)
    setup_ms = (time.perf_counter() - t0) * 1e3

    head = ref.VEDet(cfg).eval().pts_bbox_head
    with torch.no_grad():
        ref_out = head(inputs["memory"], inputs["token_encoding"], inputs["key_padding_mask"])
        lo, cls, _ = staged_forward(head, cfg, inputs["memory"], inputs["token_encoding"],
                                    inputs["key_padding_mask"], inputs["mean_dt"], Timer())
    check = float((lo - ref_out["layer_out"]).abs().max() / ref_out["layer_out"].pow(2).mean().sqrt())
    if check > 1e-4:
        print(f"staged forward differs from the module: {check:.3g}")
        return 1

    tokens, masked = len(inputs["memory"]), int(inputs["key_padding_mask"].sum())
    print(f"{cfg['name']} on {rig.name}: {tokens} tokens ({masked} masked), {cfg['num_query']} queries, "
          f"{cfg['num_layers']} layers, C {cfg['embed_dims']}; torch {torch.__version__}; "
          f"staged vs module max|diff|/rms {check:.1e}")
    print(f"setup (float64 geometry + Fourier encoding of the tokens): {setup_ms:.0f} ms")
    results = {}
    for t in a.threads:
        results[str(t)] = bench(head, cfg, inputs, t, a.repeats)
    detail = sorted(k for k in results[str(a.threads[0])] if "." in k)
    rows = [r for s in STAGES for r in [s] + ["  " + d for d in detail if d.startswith(s + ".")]]
    rows += ["sum_of_stages", "end_to_end"]
    print(f"{'stage (median ms of ' + str(a.repeats) + ')':28s}" + "".join(f"{str(t) + ' thr':>12s}" for t in a.threads))
    for r in rows:
        print(f"{r:28s}" + "".join(f"{results[str(t)][r.strip()]:12.1f}" for t in a.threads))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"config": cfg["name"], "rig": rig.name, "tokens": tokens, "masked_tokens": masked,
                       "queries": cfg["num_query"], "layers": cfg["num_layers"], "torch": torch.__version__,
                       "repeats": a.repeats, "setup_ms": setup_ms, "ms": results}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
