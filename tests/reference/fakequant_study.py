#!/usr/bin/python3
"""Fake-quantisation study of the int8 decoder's precision choices (docs/quantization.md).

The decoder of vedet_ref.py in float64 with rounding inserted per tensor class, on one case made
by make_case.py; prints, per configuration, the SQNR of every layer output against float and the
float detections above score 0.3 matched (same class, centre within 0.5 m). Scales come from the
case's own frame (percentile 99.99 for 8 bits, the maximum for 9 to 15 bits, twice the maximum
for 16 bits). Not part of the test command: a design tool.

usage: /usr/bin/python3 tests/reference/fakequant_study.py --case DIR --config CFG --rig RIG
           [--configs NAME ...] [--list]

Tensor classes: tok (features X and positional encoding P), qpos, x (residual stream, query
input, LayerNorm outputs), q (attention queries), k (cross-attention keys), kself, vself, v,
att (attention outputs), out (sublayer outputs), ffnh (FFN hidden), p (1: int16 probabilities),
w (8: int8 decoder weights per output channel, nearest rounding), or some of them with their own
bits: wq (query side: self-attention, the cross-attention query and output projections, FFN), wt
(token side: the cross-attention key and value projections), wh (the classification and
regression heads).
"""
import argparse
import json
import math
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import vedet_ref as ref  # noqa: E402

BASE = dict(tok=8, qpos=16, x=16, q=8, kself=8, vself=8, k=8, v=8, att=16, out=16, ffnh=16, p=1)
CONFIGS = {
    "tokens-only": dict(tok=8),
    "int8-all-but-residual": dict(tok=8, qpos=16, x=16, q=8, kself=8, vself=8, k=8, v=8, att=8, out=8, ffnh=8, p=1),
    "base": BASE,
    "q16": dict(BASE, q=16),
    "q16-k16": dict(BASE, q=16, k=16),
    "q13-k13": dict(BASE, q=13, k=13, kself=13),
    "int8-residual-only": dict(x=8),
    "weights-only": dict(w=8),
    "q16-k16-weights": dict(BASE, q=16, k=16, w=8),
    "weights-query-side": dict(wq=8),
    "weights-token-side": dict(wt=8),
    "weights-heads": dict(wh=8),
    "q13-k13-w8": dict(BASE, q=13, k=13, kself=13, wq=8, wt=8, wh=8),
    "q13-k13-wq12-wt8-wh8": dict(BASE, q=13, k=13, kself=13, wq=12, wt=8, wh=8),
    "q13-k13-wq16-wt8-wh8": dict(BASE, q=13, k=13, kself=13, wq=16, wt=8, wh=8),
    "q13-k13-wq12-wt8-wh12": dict(BASE, q=13, k=13, kself=13, wq=12, wt=8, wh=12),
    # Closer to the runtime: the past frame's positional encoding computed in int8 (pe: int8
    # Fourier input, weights and hidden activations), int8 box-branch hidden activations (regh).
    "runtime-wq12": dict(BASE, q=13, k=13, kself=13, wq=12, wt=8, wh=8, pe=8, regh=8),
    "runtime-wq12-pe-exact": dict(BASE, q=13, k=13, kself=13, wq=12, wt=8, wh=8, regh=8),
    "runtime-wq12-regh-exact": dict(BASE, q=13, k=13, kself=13, wq=12, wt=8, wh=8, pe=8),
    "runtime-wq12-v16": dict(BASE, q=13, k=13, kself=13, wq=12, wt=8, wh=8, pe=8, regh=8, v=16, vself=16),
    "runtime-wq12-tok16": dict(BASE, q=13, k=13, kself=13, wq=12, wt=8, wh=8, pe=8, regh=8, tok=16),
    "runtime-wq12-wt12": dict(BASE, q=13, k=13, kself=13, wq=12, wt=12, wh=8, pe=8, regh=8),
    "runtime-wq12-wh12": dict(BASE, q=13, k=13, kself=13, wq=12, wt=8, wh=12, pe=8, regh=8),
    # What the int16 options could reach together: 12-bit weights everywhere, int16 box hidden
    # (regh exact), and with 16-bit X and P.
    "runtime-w12-regh16": dict(BASE, q=13, k=13, kself=13, wq=12, wt=12, wh=12, pe=8),
    "runtime-w12-regh16-tok16": dict(BASE, q=13, k=13, kself=13, wq=12, wt=12, wh=12, pe=8, tok=16),
    "runtime-wq12-wt12-regh16": dict(BASE, q=13, k=13, kself=13, wq=12, wt=12, wh=8, pe=8),
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", required=True)
    ap.add_argument("--config", required=True)
    ap.add_argument("--rig", required=True)
    ap.add_argument("--configs", nargs="*", default=list(CONFIGS))
    a = ap.parse_args()
    torch.set_grad_enabled(False)
    global cfg, head, dec, X, P, qpos, C, H, hd, inp
    cfg = ref.load_config(a.config)
    rig = ref.Rig(a.rig)
    two = cfg["frames"] == 2
    feat = np.load(f"{a.case}/features.npy")
    prev = np.load(f"{a.case}/prev_features.npy") if two else None
    motion = json.load(open(f"{a.case}/motion.json")) if two else None
    inp = ref.decoder_inputs(cfg, rig, feat, prev, motion)
    mask = inp["key_padding_mask"]
    C = cfg["embed_dims"]; H = cfg["num_heads"]; hd = C // H
    lo_f, cls_f, box_f = evaluate(a, {}, mask)
    for name in a.configs:
        lo, cl, bx = evaluate(a, CONFIGS[name], mask)
        m, n = match(cls_f[-1], box_f[-1], cl[-1], bx[-1])
        print(f"{name:24s} layer_out " + " ".join("%.1f" % sqnr(lo_f[l], lo[l]) for l in range(lo.shape[0]))
              + f" dB | matched {m}/{n}", flush=True)


def fq_rows_(w, bits=8):
    s = w.abs().max(1, keepdim=True).values / (2 ** (bits - 1) - 1)
    w.copy_((w / s).round() * s)


def quantize_weights_(head, query=8, token=8, heads=0):
    """Per-output-channel rounding of the chosen decoder weights to the given bits (0: float),
    in place."""
    for layer in head.det_transformer.det_decoders.layers:
        for i, a in enumerate(layer.attentions):
            W, C3 = a.attn.in_proj_weight.data, a.attn.in_proj_weight.shape[0]
            C = C3 // 3
            if query:
                fq_rows_(W[:C], query) if i == 1 else fq_rows_(W, query)
                fq_rows_(a.attn.out_proj.weight.data, query)
            if token and i == 1:
                fq_rows_(W[C:], token)
        if query:
            for m in layer.ffns.modules():
                if isinstance(m, torch.nn.Linear):
                    fq_rows_(m.weight.data, query)
    if heads:
        for br in list(head.cls_branch) + list(head.reg_branch):
            for m in br.modules():
                if isinstance(m, torch.nn.Linear):
                    fq_rows_(m.weight.data, heads)


def fq_act(t, bits=8, unsigned=False):
    """Per-tensor rounding with the 99.99th-percentile clip (unsigned: [0, 2^bits - 1])."""
    T = np.percentile(t.abs().numpy(), 99.99)
    if unsigned:
        s = T / (2 ** bits - 1)
        return (t / s).round().clamp(0, 2 ** bits - 1) * s
    s = T / (2 ** (bits - 1) - 1)
    lim = 2 ** (bits - 1) - 1
    return (t / s).round().clamp(-lim, lim) * s


def int8_mlp(mlp, x):
    """Linear/GELU stack with int8 input, per-row int8 weights and int8 hidden activations."""
    h = fq_act(x)
    for m in mlp:
        if isinstance(m, torch.nn.Linear):
            w = m.weight.data.clone()
            fq_rows_(w)
            h = h @ w.T + m.bias
        else:
            h = fq_act(m(h))
    return h


def int8_reg(branch, o):
    """A box branch with int8 hidden activations (after each ReLU)."""
    h = o
    for m in branch:
        h = m(h)
        if isinstance(m, torch.nn.ReLU):
            h = fq_act(h, unsigned=True)
    return h


def evaluate(a, bits, mask):
    global head, dec, X, P, qpos
    head = ref.load_model(f"{a.case}/checkpoint.pth", cfg).double().pts_bbox_head
    if bits.get("w") == 8:
        quantize_weights_(head)
    elif bits.get("wq") or bits.get("wt") or bits.get("wh"):
        quantize_weights_(head, query=bits.get("wq", 0), token=bits.get("wt", 0),
                          heads=bits.get("wh", 0))
    X = inp["memory"].double()[~mask]
    P = head.input_ray_encoding(inp["token_encoding"].double())
    if bits.get("pe") and cfg["frames"] == 2:
        # The past frame's encoding (the second half of the tokens) through an int8 MLP.
        half = P.shape[0] // 2
        P = P.clone()
        P[half:] = int8_mlp(head.input_ray_encoding.mlp, inp["token_encoding"].double()[half:])
    P = P[~mask]
    qpos = head.query_pos().double()
    dec = head.det_transformer.det_decoders
    lo, cl, bx, _ = run(bits)
    return lo, cl, bx


def run(bits, calib=None):
    """bits: dict class -> 8/16/None(float). calib: dict name->scale (filled when None)."""
    rec = {} if calib is None else calib
    def fq(name, t, cls):
        b = bits.get(cls)
        if b is None: return t
        if calib is None:
            if b == 8: T = np.percentile(t.abs().numpy(), 99.99); s = T / 127
            elif b < 16: s = t.abs().max().item() / (2 ** (b - 1) - 1)
            else: s = 2 * t.abs().max().item() / 32767
            rec[name] = s
        s = rec[name]
        lim = 2 ** (b - 1)
        return (t / s).round().clamp(-lim, lim - 1) * s
    def mha(A, qi, ki, vi, tag, cls_q, cls_k, cls_v, cls_att, cls_out):
        W, bb = A.in_proj_weight, A.in_proj_bias
        q = fq(tag+"q", qi @ W[:C].T + bb[:C], cls_q)
        k = fq(tag+"k", ki(W[C:2*C]) + bb[C:2*C], cls_k)
        v = fq(tag+"v", vi(W[2*C:]) + bb[2*C:], cls_v)
        outs = []
        for h in range(H):
            sl = slice(h*hd, (h+1)*hd)
            s = q[:, sl] @ k[:, sl].T / hd**0.5
            e = torch.exp(s - s.max(1, keepdim=True).values)
            if bits.get("p"): e = (e * 32767).round()
            outs.append((e @ v[:, sl]) / e.sum(1, keepdim=True))
        a = fq(tag+"att", torch.cat(outs, 1), cls_att)
        return fq(tag+"out", a @ A.out_proj.weight.T + A.out_proj.bias, cls_out)
    Xq = fq("X", X, "tok"); Pq = fq("P", P, "tok"); qp = fq("qpos", qpos, "qpos")
    x = torch.zeros_like(qpos)
    outs = []
    for l, layer in enumerate(dec.layers):
        t = f"l{l}."
        if l == 0:
            x = layer.norms[0](x + layer.attentions[0](qpos + x, qpos + x, x))  # constant
            x = fq(t+"x0", x, "x")
        else:
            qin = fq(t+"sqin", x + qp, "x")
            x = fq(t+"x0", layer.norms[0](fq(t+"r0", x + mha(layer.attentions[0].attn, qin, lambda W: qin @ W.T, lambda W: x @ W.T, t+"s", "q", "kself", "vself", "att", "out"), "x")), "x")
        qin = fq(t+"cqin", x + qp, "x")
        co = mha(layer.attentions[1].attn, qin, lambda W: Xq @ W.T + Pq @ W.T, lambda W: Xq @ W.T, t+"c", "q", "k", "v", "att", "out")
        if l == 0: pass
        x = fq(t+"x1", layer.norms[1](fq(t+"r1", x + co, "x")), "x")
        f = layer.ffns[0].layers
        hh = fq(t+"fh", torch.relu(f[0][0](x)), "ffnh")
        fo = fq(t+"fo", f[1](hh), "out")
        x = fq(t+"x2", layer.norms[2](fq(t+"r2", x + fo, "x")), "x")
        outs.append(fq(t+"o", dec.post_norm(x), "x"))
    lo = torch.stack(outs)
    cls = torch.stack([head.cls_branch[l](o) for l, o in enumerate(lo)])
    reg = torch.stack([int8_reg(head.reg_branch[l], o) if bits.get("regh") else head.reg_branch[l](o)
                       for l, o in enumerate(lo)])
    box = ref.correct_boxes(reg, head.query_points.double(), cfg["pc_range"], inp["mean_dt"])
    return lo, cls, box, rec

def sqnr(a, b):
    err = ((a - b) ** 2).sum().item()
    return float("inf") if err == 0 else 10 * np.log10((a ** 2).sum().item() / err)
def match(cf, bf, cq, bq):
    df = ref.decode(cf, bf, cfg); dq = ref.decode(cq, bq, cfg)
    df = [d for d in df if d["score"] >= 0.3]; dq = [d for d in dq if d["score"] >= 0.3]
    used = set(); m = 0
    for d in df:
        best = None; bd = 0.5
        for j, e in enumerate(dq):
            if j in used or e["label"] != d["label"]: continue
            dist = math.hypot(e["center"][0]-d["center"][0], e["center"][1]-d["center"][1])
            if dist <= bd: bd, best = dist, j
        if best is not None: used.add(best); m += 1
    return m, len(df)



if __name__ == "__main__":
    main()
