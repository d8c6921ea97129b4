#!/usr/bin/python3
"""Renders docs/performance.md from vedet-bench's JSON and bench_torch.py's JSON."""
import json
import platform
import sys


def cpu_model():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main():
    fl = json.load(open(sys.argv[1]))
    th = json.load(open(sys.argv[2]))
    command = sys.argv[3]
    med = {}
    for b in fl["benchmarks"]:
        if b.get("aggregate_name") == "median":
            med[b["run_name"]] = b
    ctx = fl["context"]

    def ours(threads):
        b = med[f"BM_FloatDecoderFrame/{threads}/min_time:2.000/real_time"]
        enc = med[f"BM_FloatTokenEncoding/{threads}/real_time"]["real_time"]
        return b, enc

    out = []
    p = out.append
    p("# Performance")
    p("")
    p("Measured by `" + command + "` (generated file; rerun to refresh).")
    p("")
    p(f"Machine: {cpu_model()}, {ctx.get('num_cpus')} cores; CPU features seen by vedet-rt: "
      f"{ctx.get('cpu_features')}. PyTorch {th['torch']} (OpenBLAS, `OPENBLAS_CORETYPE` and "
      "`OPENBLAS_L2_SIZE` unset for that command only). Both sides run on random weights and "
      "inputs of the same shapes: " + f"{th['tokens']} tokens, {th['queries']} queries, "
      f"{th['layers']} layers. Times are medians of 3 repetitions after a warm-up run.")
    p("")
    p("## Float path (fp32, Eigen) against PyTorch fp32, per frame")
    p("")
    p("The float path treats the current frame's token positional encoding and the query "
      "encoding as constants of the rig and checkpoint (computed once when the decoder is "
      "built, as the int8 runtime will store them); per frame it encodes only the past frame's "
      "tokens. PyTorch's `pos_enc` encodes every token of both frames each run. The row "
      "'float path, both frames encoded' adds one more frame's encoding to the float path's "
      "time, for a like-for-like comparison.")
    p("")
    p("| stage (ms) | float 1 thr | torch 1 thr | torch / float | float 2 thr | torch 2 thr | torch / float |")
    p("|---|---|---|---|---|---|---|")
    stages = [("positional encoding", "pe_ms", "pos_enc"), ("projections", "proj_ms", "projections"),
              ("attention", "attn_ms", "attention"), ("FFN", "ffn_ms", "ffn"),
              ("residual adds and LayerNorms", "norms_ms", "norms"), ("heads", "heads_ms", "heads")]
    rows = {}
    for t in (1, 2):
        b, enc = ours(t)
        rows[t] = (b, enc, th["ms"][str(t)])
    for name, ok, tk in stages:
        cells = []
        for t in (1, 2):
            b, _, tm = rows[t]
            f, g = b[ok], tm[tk]
            cells += [f"{f:.0f}", f"{g:.0f}", f"{g / f:.2f}x" if f > 0 else "-"]
        p(f"| {name} | " + " | ".join(cells) + " |")
    cells = []
    for t in (1, 2):
        b, _, tm = rows[t]
        f = sum(b[ok] for _, ok, _ in stages) + b["other_ms"]
        g = tm["sum_of_stages"]
        cells += [f"{f:.0f}", f"{g:.0f}", f"{g / f:.2f}x"]
    p("| sum of the stages | " + " | ".join(cells) + " |")
    cells = []
    for t in (1, 2):
        b, _, tm = rows[t]
        f, g = b["real_time"], tm["end_to_end"]
        cells += [f"**{f:.0f}**", f"**{g:.0f}**", f"**{g / f:.2f}x**"]
    p("| **whole decoder (end to end)** | " + " | ".join(cells) + " |")
    cells = []
    for t in (1, 2):
        b, enc, tm = rows[t]
        f, g = b["real_time"] + enc, tm["end_to_end"]
        cells += [f"{f:.0f}", f"{g:.0f}", f"{g / f:.2f}x"]
    p("| float path, both frames encoded | " + " | ".join(cells) + " |")
    p("")
    p("PyTorch's per-stage times come from a decomposed forward on the module's own weights "
      "(F.linear for the projections, torch.matmul + softmax for the attention, checked "
      "against the module output); its sum is larger than the module's own end-to-end "
      "forward, whose fused multi-head attention is faster than the decomposition. The "
      "end-to-end row times one frame decoded from features by each side (the float path "
      "encoding the past frame's tokens, PyTorch both frames'; the row after it adds the "
      "second frame's encoding to the float path). The float path's stages are timed inside its own run; the sum includes token gathering "
      "and the final decode.")
    p("")
    e1 = rows[1][2]["end_to_end"] / rows[1][0]["real_time"]
    e2 = rows[2][2]["end_to_end"] / rows[2][0]["real_time"]
    p(f"End to end, the float path is {e1:.2f}x as fast as PyTorch fp32 with one thread and "
      f"{e2:.2f}x with two.")
    p("")
    faster = [n for n, ok, tk in stages if rows[1][2][tk] > rows[1][0][ok]]
    slower = [n for n, ok, tk in stages if rows[1][2][tk] <= rows[1][0][ok]]
    p("Per stage with one thread, the float path is faster at: " + ", ".join(faster) +
      "; PyTorch (OpenBLAS sgemm) is faster at: " + (", ".join(slower) or "nothing") +
      ". The float path's lead comes from the positional encoding (the first layer split per "
      "camera and per token: 384 instead of 1280 inputs per token) and the streamed "
      "attention (no queries x tokens score matrix in memory); Eigen's GEMM is a little "
      "behind OpenBLAS on the plain projections.")
    p("")
    s1, s2 = rows[1][0]["real_time"], rows[2][0]["real_time"]
    p(f"Two threads against one: float path {s1 / s2:.2f}x, PyTorch "
      f"{rows[1][2]['end_to_end'] / rows[2][2]['end_to_end']:.2f}x.")
    p("")
    p("## fp32 throughput of the selected float kernels (one thread)")
    p("")
    p("The fp32 FMA peak of this kind of machine (AMD Zen 5, AVX-512) is quoted as about 230 "
      "GFLOP/s per core (not measured by this script). The "
      "attention kernel (Eigen products on 256-key tiles, online softmax) is the float path's "
      "least efficient part; it dominates the frame.")
    p("")
    p("| operation | GFLOP/s | kernels |")
    p("|---|---|---|")
    for name, b in sorted(med.items()):
        if name.startswith("BM_FloatLinear/"):
            r, i, o = name.split("/")[1:4]
            p(f"| {r} x {i} -> {o} | {b['GFLOPS'] / 1e9:.0f} | {b.get('label', '')} |")
    for name, b in sorted(med.items()):
        if name.startswith("BM_FloatAttentionHead/"):
            r, t, h = name.split("/")[1:4]
            p(f"| attention, one head: {r} queries x {t} keys, dim {h} (both products) | "
              f"{b['GFLOPS'] / 1e9:.0f} | {b.get('label', '')} |")
    p("")
    p("## Token positional encoding of one frame")
    p("")
    for t in (1, 2):
        tokens = int(med[f"BM_FloatTokenEncoding/{t}/real_time"]["tokens"])
        p(f"- {t} thread(s): {rows[t][1]:.0f} ms for {tokens} tokens "
          "(first layer split into a per-camera vector and a per-token ray part).")
    print("\n".join(out))


if __name__ == "__main__":
    main()
