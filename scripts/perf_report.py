#!/usr/bin/python3
"""Renders docs/performance.md and its plot from scripts/compare_peers.sh's measurements:
vedet-bench's JSON (int8 backends, float path), the PyTorch and XNNPACK timers' JSON lines,
bench_torch.py's decoder timings and the peak resident memory of vedet-run."""
import argparse
import json
import os
import platform


def cpu_model():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def short_name(name):
    if name.endswith("/real_time"):
        name = name[: -len("/real_time")]
    return "/".join(p for p in name.split("/") if not p.startswith(("min_time:", "iterations:")))


def bench_rows(path, aggregate="median"):
    """run_name -> benchmark entry (the median of the repetitions, or the single run)."""
    d = json.load(open(path))
    out = {}
    for b in d["benchmarks"]:
        if "aggregate_name" in b and b["aggregate_name"] != aggregate:
            continue
        out[short_name(b["run_name"])] = b
    return d["context"], out


def bench_cv(path):
    """run_name -> coefficient of variation of the repetitions' times (when repeated)."""
    return {short_name(b["run_name"]): b["real_time"] for b in json.load(open(path))["benchmarks"]
            if b.get("aggregate_name") == "cv"}


NOISY_CV = 0.05  # repetitions spread beyond this: the figure was disturbed


def ms_of(b):
    unit = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}[b.get("time_unit", "ns")]
    return b["real_time"] * unit


def jsonl(path):
    return [json.loads(line) for line in open(path) if line.strip()]


def pct(x):
    return f"{100 * x:.0f}%"


def arm_mca_section(p, path, gemm, att):
    """The ARM estimates of scripts/arm_mca.py (llvm-mca), beside this run's x86 figures."""
    d = json.load(open(path))
    cores = d["cores"]
    hd = d["head_dim"]
    labels = {"gemm_s8s8": "int8 GEMM tile s8 x s8, GOPS",
              "attention_scores": f"attention scores q.k, ns per pair (hd {hd})",
              "attention_pv": f"attention P.V, ns per pair (hd {hd})",
              "softmax_exp": "softmax exp, ns per key",
              "attention_pair": f"**attention pair loop, scores + exp + P.V, ns per pair (hd {hd})**"}
    p("## ARM estimates (llvm-mca, not measured)")
    p("")
    clocks = "; ".join(f"{c['name']} {c['ghz']} GHz ({c['board']})" for c in cores)
    p(f"Static estimates for aarch64 cores, no ARM hardware involved: `{d['command']}` compiles the "
      f"aarch64 kernels with {d['compiler']} (`-O3 -S`, the aarch64 build's flags), cuts each "
      "kernel's innermost hot loop out of the assembly (the extraction rule is in the script's "
      f"docstring) and runs it through llvm-mca ({d['llvm_mca']}, `-mcpu` per core, "
      f"{d['iterations']} iterations). The work of one iteration is counted from the code: GEMM "
      "multiply-adds (2 operations each); attention per query-key pair and head at head dim "
      f"{hd} (a scores iteration is 4 pairs x 8 int16 elements by smlal, or 16 int8 elements, "
      "or 16 13-bit int16 elements split into bytes, by sdot; a P.V iteration 8 keys x 32 "
      "elements by smlal or 16 keys x 32 by sdot with e_j split into bytes; an exp iteration 8 "
      "keys); the pair loop adds the three. The decoder's 13-bit queries and keys are the int16 "
      "rows; the int8 row is `--qk-bits 8`. In brackets: llvm-mca's cycles per loop "
      f"iteration (per pair for the pair loop). Assumed clocks of typical boards, not measured: "
      f"{clocks}. llvm-mca models the core's pipeline from its scheduling model only: no caches, "
      "no memory stalls, no branch mispredictions, and only the inner loops count (no "
      "epilogues, packing or per-row softmax bookkeeping), so these are upper bounds of "
      "throughput.")
    p("")
    p("| loop | backend | " + " | ".join(c["name"] for c in cores) + " |")
    p("|---|---|" + "---|" * len(cores))
    for l in d["loops"]:
        what = labels.get(l["loop"], l["loop"]) + (f" (`{l['kernel']}`)" if l.get("kernel") else
                                                    f" ({l['variant']})")
        cells = []
        for c in cores:
            r = l["per_core"][c["cpu"]]
            if r.get("figure") is None:
                cells.append("- (no " + ", ".join(r.get("missing", ["model"])) + ")")
            elif l["unit"] == "GOPS":
                cells.append(f"{r['figure']:.0f} ({r['cycles']:.1f})")
            else:
                cells.append(f"{r['figure']:.2f} ({r['cycles']:.1f})")
        p(f"| {what} | {l['backend']} | " + " | ".join(cells) + " |")
    p("")
    notes = []
    models = {c["cpu"]: next((l["per_core"][c["cpu"]]["sched_model"] for l in d["loops"]
                              if l["per_core"][c["cpu"]].get("sched_model")), None) for c in cores}
    for c in cores:
        model = models[c["cpu"]]
        if model and model != c["name"]:
            note = (f"LLVM has no scheduling model of its own for the {c['name']}: llvm-mca runs "
                    f"it on its {model} model, so that column is a rough estimate")
            if c["cpu"] == "cortex-a76" and models.get("neoverse-n1") == "Neoverse-N1":
                note += (" (the Neoverse-N1 is derived from the Cortex-A76: its column, at the "
                         "A76's clock, is the closer estimate)")
            notes.append(note)
    x = d.get("i8mm_core")
    tiles = {l["backend"]: l["per_core"].get(x["cpu"], {}) for l in d["loops"]
             if x and l["loop"] == "gemm_s8s8"}
    if tiles.get("i8mm", {}).get("macs_per_cycle"):
        notes.append(f"none of these cores has i8mm; on LLVM's {x['name']} model the GEMM tiles do "
                     + ", ".join(f"{r['macs_per_cycle']:.1f} ({be})" for be, r in tiles.items()
                                 if r.get("macs_per_cycle")) + " multiply-adds per cycle")
    if notes:
        p(". ".join(n[0].upper() + n[1:] for n in notes) + ".")
        p("")
    meas = []
    s8 = {}
    for (kind, _), by_be in gemm.items():
        for be, v in by_be.items():
            if kind == "s8s8_s8" and be != "scalar":
                s8.setdefault(be, []).append(v[0])
    for be in sorted(s8, key=lambda b: -max(s8[b])):
        meas.append(f"int8 GEMM s8s8_s8 {be} {min(s8[be]):.0f} to {max(s8[be]):.0f} GOPS")
    if att:
        big = max(att, key=lambda s: int(s.split("x")[1]))
        rows, tokens = (int(v) for v in big.split("x")[:2])
        for be, b in att[big].items():
            if be != "scalar":
                meas.append(f"fused attention {be} {ms_of(b) * 1e6 / (rows * tokens):.2f} ns per "
                            f"pair ({big})")
    if meas:
        p("Measured (x86, this run's machine, one thread; whole kernels as the decoder calls them, "
          "caches and memory included), for the same kinds of loop: " + "; ".join(meas) + ".")
        p("")


def main():
    ap = argparse.ArgumentParser()
    for f in ("out", "plot", "bench", "bench-scalar", "torch", "torch-linear", "xnnpack", "rss",
              "convert", "checkpoint", "model", "command"):
        ap.add_argument("--" + f, required=True)
    # ONNX Runtime (bench/peers/ort_decoder.py lines; peer_accuracy.py; synthetic_eval.py's summary)
    for f in ("peers", "peer-accuracy", "vedet-accuracy", "ort-version", "ov-version", "torch2-version",
              "litert-version"):
        ap.add_argument("--" + f)
    ap.add_argument("--arm-mca", help="scripts/arm_mca.py's JSON: the ARM estimates section")
    a = ap.parse_args()
    peers = jsonl(a.peers) if a.peers else []
    ctx, B = bench_rows(a.bench)
    cv = bench_cv(a.bench)
    _, S = bench_rows(a.bench_scalar)
    th = json.load(open(a.torch))
    tl = jsonl(a.torch_linear)
    xn = jsonl(a.xnnpack)
    rss = json.load(open(a.rss))

    peaks = {n.split("/")[1]: b["GOPS"] / 1e9 for n, b in B.items() if n.startswith("BM_Int8Peak/")}
    backends = [k for k in peaks]  # best first, as registered
    gemm = {}  # shape -> backend -> (kind, GOPS, label)
    for n, b in B.items():
        if n.startswith("BM_Int8Gemm/"):
            _, be, kind, shape = n.split("/")[:4]
            gemm.setdefault((kind, shape), {})[be] = (b["GOPS"] / 1e9, b.get("label", ""))
    for n, b in S.items():
        if n.startswith("BM_Int8Gemm/"):
            _, be, kind, shape = n.split("/")[:4]
            gemm.setdefault((kind, shape), {})[be] = (b["GOPS"] / 1e9, b.get("label", ""))
    att = {}  # tokens -> backend -> entry
    for src in (B, S):
        for n, b in src.items():
            if n.startswith("BM_Int8Attention/"):
                _, be, shape = n.split("/")[:3]
                att.setdefault(shape, {})[be] = b
    att8 = {}  # the same with int8 Q and K (--qk-bits 8)
    for n, b in B.items():
        if n.startswith("BM_Int8AttentionQk8/"):
            _, be, shape = n.split("/")[:3]
            att8.setdefault(shape, {})[be] = b
    dec = {}  # (backend, threads) -> entry
    for n, b in B.items():
        if n.startswith("BM_Int8DecoderFrame/"):
            _, be, t = n.split("/")[:3]
            dec[(be, int(t.split(":")[1]))] = b
    flt = {int(n.split("/")[1]): b for n, b in B.items() if n.startswith("BM_FloatDecoderFrame/")}
    best = next((be for be in backends if (be, 1) in dec), None)

    peer = {}  # (kind, shape, threads) -> GOPS
    for r in tl + [dict(r, kind="xnnpack_qs8") for r in xn]:
        peer[(r["kind"], r["shape"], r["threads"])] = r["gops"]

    out = []
    p = out.append
    p("# Performance")
    p("")
    p(f"Measured by `{a.command}` (generated file: rerun to refresh; about 20 minutes).")
    p("")
    load = json.load(open(a.rss)).get("loadavg_before", "")
    p(f"Machine: {cpu_model()}, {ctx.get('num_cpus')} cores at {ctx.get('mhz_per_cpu')} MHz "
      f"(as reported); CPU features seen by vedet-rt: {ctx.get('cpu_features')}. Configuration "
      f"`{os.path.basename(ctx.get('config', ''))}` on rig `{os.path.basename(ctx.get('rig', ''))}`: "
      f"{th['tokens']} tokens of which {th['masked_tokens']} are padding (the int8 path drops "
      f"them), {th['queries']} queries, {th['layers']} layers; random weights and inputs. PyTorch "
      f"{th['torch']}: fp32 on OpenBLAS (`OPENBLAS_CORETYPE` and `OPENBLAS_L2_SIZE` unset for "
      "those commands only), dynamic int8 Linear on oneDNN; XNNPACK is Debian's "
      "`libxnnpack-dev` (qs8 fully-connected, per-tensor weight scale). Times are medians of "
      "3 repetitions (5 for the peers' GEMMs) after a warm-up. Load average when the run "
      f"started: {load or 'not recorded'} (anything above 0.5 on 2 cores disturbs the figures; "
      "the 2-thread ones most).")
    p("")
    noisy = sorted((n, c) for n, c in cv.items() if c > NOISY_CV)
    top = next(iter(peaks), None)
    over_peak = [f"{s} ({v[top][0]:.0f} GOPS)" for (k, s), v in sorted(gemm.items())
                 if top in v and v[top][0] > peaks[top]]
    peak_disturbed = bool(over_peak)
    if noisy or over_peak:
        text = "**Disturbed figures in this run.** "
        if noisy:
            text += (f"Repetitions spread by more than {NOISY_CV:.0%} (coefficient of variation): "
                     + ", ".join(f"`{n}` ({c:.1%})" for n, c in noisy) + ". ")
        if over_peak:
            text += (f"GEMMs measured above the {top} peak loop ({peaks[top]:.0f} GOPS): "
                     + ", ".join(over_peak) + "; the peak loop itself ran slow, so every fraction "
                     "of the peak is overstated and the GEMM target is not judged on this run. ")
        p(text + "A target row that rests on a disturbed figure says so.")
        p("")

    # ---- summary against the targets
    p("## Targets")
    p("")
    p("| target | measured | met |")
    p("|---|---|---|")
    rows = []
    if best:
        pk = peaks[best]
        weight_shapes = [(k, s) for (k, s) in gemm if k in ("s8s8_s8", "dual_s8s8_s16")]
        effs = [gemm[ks][best][0] / pk for ks in weight_shapes if best in gemm[ks]]
        if effs:
            rows.append((f"int8 token / PE GEMMs >= 75% of the {best} peak ({pk:.0f} GOPS), 1 thread",
                         f"{pct(min(effs))} to {pct(max(effs))}" +
                         (" (peak loop disturbed: not judged)" if peak_disturbed else ""),
                         None if peak_disturbed else min(effs) >= 0.75))
        q_shapes = [(k, s) for (k, s) in gemm if k == "s16s8_s16"]
        qeffs = [gemm[ks][best][0] / pk for ks in q_shapes if best in gemm[ks]]
        if qeffs:
            rows.append(("query-side int16 x int8 GEMMs, fraction of the same int8 peak",
                         f"{pct(min(qeffs))} to {pct(max(qeffs))}", None))
        big = max(att, key=lambda s: int(s.split("x")[1]))
        if best in att[big]:
            e = att[big][best]["GOPS"] / 1e9 / pk
            # An overstated fraction below the target is still a miss.
            rows.append((f"fused cross-attention ({big}) >= 60% of peak",
                         pct(e) + (" (of a disturbed peak: overstated)" if peak_disturbed else ""),
                         e >= 0.60))
        def flag(*names):
            bad = [f"cv {cv[n]:.1%} of {n[3:]}" for n in names if cv.get(n, 0) > NOISY_CV]
            return f" (disturbed: {', '.join(bad)})" if bad else ""
        for t in (1, 2):
            dn = f"BM_Int8DecoderFrame/{best}/threads:{t}"
            if (best, t) in dec and t in flt:
                r = ms_of(flt[t]) / ms_of(dec[(best, t)])
                rows.append((f"whole int8 decoder >= 3x the float path, {t} thread(s)",
                             f"{r:.2f}x" + flag(dn, f"BM_FloatDecoderFrame/{t}"), r >= 3))
            if (best, t) in dec and str(t) in th["ms"]:
                r = th["ms"][str(t)]["end_to_end"] / ms_of(dec[(best, t)])
                rows.append((f"whole int8 decoder >= 4x PyTorch fp32, {t} thread(s)",
                             f"{r:.2f}x" + flag(dn), r >= 4))
        if (best, 1) in dec and (best, 2) in dec:
            r = ms_of(dec[(best, 1)]) / ms_of(dec[(best, 2)])
            rows.append(("2 threads >= 1.8x 1 thread (whole int8 decoder)",
                         f"{r:.2f}x" + flag(f"BM_Int8DecoderFrame/{best}/threads:1",
                                            f"BM_Int8DecoderFrame/{best}/threads:2"), r >= 1.8))
        # Against the runtimes a user would pick instead, at one thread (the peers' own medians).
        if (best, 1) in dec and peers:
            i8 = ms_of(dec[(best, 1)])
            dn = f"BM_Int8DecoderFrame/{best}/threads:1"
            one = {r["peer"]: r["ms"] for r in peers if r["threads"] == 1}
            ort = [(n, v) for n, v in one.items() if n.startswith("ONNX Runtime") and "fp32" in n]
            if ort:
                n, v = ort[0]
                rows.append((f"whole int8 decoder >= 3x {n}, 1 thread", f"{v / i8:.2f}x" + flag(dn),
                             v / i8 >= 3))
            if 1 in flt:
                r = ms_of(flt[1]) / i8
                rows.append(("whole int8 decoder >= 2.5x the float path, 1 thread",
                             f"{r:.2f}x" + flag(dn, "BM_FloatDecoderFrame/1"), r >= 2.5))
            int8_peers = [(v, n) for n, v in one.items() if "int8" in n]
            if int8_peers:
                v, n = min(int8_peers)
                rows.append(("whole int8 decoder >= 1.5x the fastest int8 peer, 1 thread",
                             f"{v / i8:.2f}x ({n}, {v:.0f} against {i8:.0f} ms)" + flag(dn),
                             v / i8 >= 1.5))
        if (best, 1) in dec and (best, 2) in dec:
            r = ms_of(dec[(best, 1)]) / ms_of(dec[(best, 2)])
            rows.append(("2 threads >= 1.9x 1 thread (whole int8 decoder)",
                         f"{r:.2f}x" + flag(f"BM_Int8DecoderFrame/{best}/threads:1",
                                            f"BM_Int8DecoderFrame/{best}/threads:2"), r >= 1.9))
        if best in att[big]:
            rows_, tokens_ = (int(v) for v in big.split("x")[:2])
            npp = ms_of(att[big][best]) * 1e6 / (rows_ * tokens_)
            also = ""
            if best in att8.get(big, {}):
                npp8 = ms_of(att8[big][best]) * 1e6 / (rows_ * tokens_)
                also = f" (with `--qk-bits 8`: {npp8:.2f} ns" + flag(f"BM_Int8AttentionQk8/{best}/{big}") + ")"
            rows.append((f"attention <= 0.40 ns per query-key pair and head ({big}), 1 thread",
                         f"{npp:.2f} ns" + flag(f"BM_Int8Attention/{best}/{big}") + also,
                         npp <= 0.40))
        # The image backbone: its 1x1 and 3x3 convolutions with >= 128 input and output channels,
        # and the whole backbone against the float path.
        convs = []
        for n, b in B.items():
            parts = n.split("/")
            if n.startswith(f"BM_Int8Conv/{best}/") and len(parts) >= 5:
                cin = int(parts[2].split("x")[2])
                k = int(parts[3][1:].split("s")[0])
                cout = int(parts[4])
                if k in (1, 3) and cin >= 128 and cout >= 128:
                    convs.append(b["GOPS"] / 1e9 / pk)
        if convs:
            rows.append((f"image backbone: every 1x1 / 3x3 convolution with >= 128 channels >= 70% of the {best} peak, 1 thread",
                         f"{pct(min(convs))} to {pct(max(convs))}" +
                         (" (peak loop disturbed: not judged)" if peak_disturbed else ""),
                         None if peak_disturbed else min(convs) >= 0.70))
        for t in (1, 2):
            fi = f"BM_ImageBackbone/float/threads:{t}"
            ii = f"BM_ImageBackbone/int8/{best}/threads:{t}"
            if fi in B and ii in B:
                r = ms_of(B[fi]) / ms_of(B[ii])
                rows.append((f"image backbone (V-99-eSE, 640x1600) int8 >= 3x the float path, {t} thread(s)",
                             f"{r:.2f}x ({ms_of(B[ii]):.0f} against {ms_of(B[fi]):.0f} ms per camera)" + flag(fi, ii),
                             r >= 3))
        per_tok = {int(s.split("x")[1]): 1e9 * att[s][best]["ns_per_token"] for s in att
                   if best in att[s] and int(s.split("x")[1]) >= 6000}
        if len(per_tok) >= 2:
            lo, hi = min(per_tok.values()), max(per_tok.values())
            rows.append(("attention cost per token constant within 15%, 6,000 to 48,000 tokens",
                         f"{hi / lo - 1:.1%} spread ({', '.join(f'{k}: {v:.1f} ns' for k, v in sorted(per_tok.items()))})",
                         hi / lo <= 1.15))
    for what, m, ok in rows:
        p(f"| {what} | {m} | {'-' if ok is None else ('yes' if ok else '**no**')} |")
    p("")
    p("What stands in the way of the unmet targets, measured: docs/performance-analysis.md.")
    p("")

    # ---- peaks
    p("## Integer peak per backend (one thread)")
    p("")
    p("A tight loop of the backend's dot-product instruction with 10-12 independent "
      "accumulators (`BM_Int8Peak`); 2 operations per multiply-add.")
    p("")
    p("| backend | instruction | GOPS |")
    p("|---|---|---|")
    for n, b in B.items():
        if n.startswith("BM_Int8Peak/"):
            p(f"| {n.split('/')[1]} | {b.get('label', '')} | {b['GOPS'] / 1e9:.0f} |")
    p("")

    # ---- GEMMs
    p("## GEMMs on the decoder's shapes (one thread, GOPS)")
    p("")
    p("This runtime's kernels are called as the decoder calls them (64-row blocks, requantisation "
      "fused into the store). The percentage is of the backend's own peak. PyTorch's dynamic "
      "int8 time includes quantising its input; XNNPACK's qs8 operator takes int8 input.")
    p("")
    cols = [be for be in backends] + ["scalar"]
    p("| shape (M x K -> N) | kind | " + " | ".join(f"int8 {c}" for c in cols) +
      " | PyTorch fp32 | PyTorch dynamic int8 | XNNPACK qs8 | best int8 / best peer |")
    p("|---|---|" + "---|" * (len(cols) + 4))
    for (kind, shape) in sorted(gemm, key=lambda ks: (ks[0], ks[1])):
        g = gemm[(kind, shape)]
        m, k, n = shape.split("x")
        cells = []
        for c in cols:
            if c in g:
                v = g[c][0]
                cells.append(f"{v:.0f}" + (f" ({pct(v / peaks[c])})" if c in peaks else ""))
            else:
                cells.append("-")
        pf = peer.get(("torch_fp32", shape, 1))
        pq = peer.get(("torch_dynamic_int8", shape, 1))
        px = peer.get(("xnnpack_qs8", shape, 1))
        ours = max((g[c][0] for c in backends if c in g), default=None)
        bestpeer = max([v for v in (pf, pq, px) if v], default=None)
        ratio = f"{ours / bestpeer:.2f}x" if ours and bestpeer else "-"
        label = next(iter(g.values()))[1]
        p(f"| {m} x {k} -> {n} ({label}) | {kind} | " + " | ".join(cells) +
          f" | {pf or '-'} | {pq or '-'} | {px or '-'} | {ratio} |")
    p("")
    two = [(s, peer.get(("torch_dynamic_int8", s, 2)), peer.get(("xnnpack_qs8", s, 2)))
           for (_, s) in sorted(gemm)]
    if any(v for _, v, _ in two):
        p("Peers with two threads (GOPS): " + "; ".join(
            f"{s}: PyTorch dynamic int8 {q}, XNNPACK {x}" for s, q, x in sorted(set(two))) + ".")
        p("")

    # ---- image backbone convolutions
    conv = {}  # shape -> backend -> (GOPS, per camera)
    for n, b in B.items():
        if n.startswith("BM_Int8Conv/"):
            parts = n.split("/")
            be, shape = parts[1], "/".join(parts[2:5])
            conv.setdefault(shape, {})[be] = (b["GOPS"] / 1e9, int(b.get("per_camera", 1)), ms_of(b))
    if conv:
        p("## The image backbone's convolutions (V-99-eSE + CPFPN, one 640x1600 camera, one thread)")
        p("")
        p("Every distinct convolution shape of the released backbone as the int8 image network "
          "runs it (implicit GEMM in 64-pixel im2col tiles on the backend's packed GEMM; "
          "`BM_Int8Conv`), GOPS and the fraction of the backend's own peak; the last row sums "
          "count x time over the shapes (one camera's convolutions).")
        p("")
        p("| input (H x W x C) / kernel, stride / output C | per camera | " +
          " | ".join(f"int8 {be}" for be in backends) + " |")
        p("|---|---|" + "---|" * len(backends))
        total = {be: 0.0 for be in backends}
        for shape in sorted(conv, key=lambda s: [int(x) if x.isdigit() else x
                                                 for x in s.replace("x", "/").replace("k", "/").split("/")]):
            row = conv[shape]
            count = next(iter(row.values()))[1]
            cells = []
            for be in backends:
                if be in row:
                    v, _, ms = row[be]
                    total[be] += count * ms
                    cells.append(f"{v:.0f} ({pct(v / peaks[be])})")
                else:
                    cells.append("-")
            p(f"| {shape} | {count} | " + " | ".join(cells) + " |")
        p("| **all convolutions of one camera, ms** | | " +
          " | ".join(f"{total[be]:.0f}" for be in backends) + " |")
        p("")

    # ---- the whole image backbone
    bbf = {int(n.split(":")[-1]): b for n, b in B.items() if n.startswith("BM_ImageBackbone/float/")}
    bbi = {}
    for n, b in B.items():
        if n.startswith("BM_ImageBackbone/int8/"):
            bbi[int(n.split(":")[-1])] = (n.split("/")[2], b)
    if bbf and bbi:
        p("## The whole image backbone (V-99-eSE + CPFPN, one 640x1600 camera)")
        p("")
        p("Random He-scaled weights and a smooth random image (`BM_ImageBackbone`): the float path "
          "(`FloatImageNet`) and the int8 image network (`Int8ImageNet`, the best backend, quantised "
          "from the float path's ranges on the same image); 339.85 G multiply-adds per camera, a "
          "frame is six cameras, one camera at a time.")
        p("")
        p("| threads | float ms / camera | int8 ms / camera | int8 / float | int8 GOPS (of peak) | "
          "float s / frame | int8 s / frame |")
        p("|---|---|---|---|---|---|---|")
        for t in sorted(bbf):
            if t not in bbi:
                continue
            be, bi = bbi[t]
            fm, im = ms_of(bbf[t]), ms_of(bi)
            g = bi["GOPS"] / 1e9
            pk = peaks.get(be)
            p(f"| {t} | {fm:.0f} | {im:.0f} ({be}) | {fm / im:.2f}x | {g:.0f}"
              f" ({pct(g / (pk * t)) if pk else '-'} of {t} x peak) | {6 * fm / 1e3:.2f} | {6 * im / 1e3:.2f} |")
        if 1 in bbi and 2 in bbi:
            p("")
            p(f"Two threads against one: int8 {ms_of(bbi[1][1]) / ms_of(bbi[2][1]):.2f}x, float "
              f"{ms_of(bbf[1]) / ms_of(bbf[2]):.2f}x.")
        p("")

    # ---- attention
    p("## Fused attention (one head, all query rows, one thread)")
    p("")
    p("int16 13-bit queries and keys (the default), or int8 ones (`--qk-bits 8`: on avx512vnni "
      "and avxvnni `Q K^T` by `vpdpbusd`), int8 values, int16 probabilities; GOPS counts the useful "
      "work, 4 x rows x tokens x head dim (Q K^T and P V, each computed once: the softmax is one "
      "pass over tiles of 256 keys).")
    p("")
    p("| rows x tokens x hd | backend | ms | GOPS | of peak | ns per token |")
    p("|---|---|---|---|---|---|")
    for table, what in ((att, ""), (att8, ", int8 Q and K (`--qk-bits 8`)")):
        for shape in sorted(table, key=lambda s: int(s.split("x")[1])):
            for be in cols:
                if be in table[shape]:
                    b = table[shape][be]
                    g = b["GOPS"] / 1e9
                    p(f"| {shape}{what} | {be} | {ms_of(b):.1f} | {g:.1f} | "
                      f"{pct(g / peaks[be]) if be in peaks else '-'} | {1e9 * b['ns_per_token']:.1f} |")
    for n, b in B.items():
        if n.startswith("BM_FloatAttentionHead/"):
            p(f"| float path {n.split('/', 1)[1]} | {b.get('label', '')} | {ms_of(b):.1f} | "
              f"{b['GFLOPS'] / 1e9:.1f} GFLOP/s | - | - |")
    p("")

    # ---- residual add + LayerNorm
    norm = {n.split("/")[1]: b for n, b in B.items() if n.startswith("BM_Int8AddNorm/")}
    if norm:
        shape = next(n for n in B if n.startswith("BM_Int8AddNorm/")).split("/")[2]
        p(f"## Residual add and LayerNorm ({shape}, one thread)")
        p("")
        p("The query side's `x = LN(x + sub)` as the decoder calls it (64-row blocks, int16 in "
          "and out); the scalar kernel is the reference.")
        p("")
        p("| backend | us | ns per row | vs scalar |")
        p("|---|---|---|---|")
        base = norm.get("scalar")
        for be in cols:
            if be in norm:
                b = norm[be]
                t = 1e3 * ms_of(b)
                p(f"| {be} | {t:.0f} | {1e9 * b['ns_per_row']:.0f} | "
                  f"{(ms_of(base) / ms_of(b)) if base else 0:.1f}x |")
        p("")

    # ---- whole decoder
    p("## The whole decoder per frame")
    p("")
    p("| path | 1 thread (ms) | 2 threads (ms) | 2 thr / 1 thr |")
    p("|---|---|---|---|")
    for be in backends:
        if (be, 1) in dec:
            t1, t2 = ms_of(dec[(be, 1)]), ms_of(dec.get((be, 2), dec[(be, 1)]))
            p(f"| int8, {be} | {t1:.0f} | {t2:.0f} | {t1 / t2:.2f}x |")
    if 1 in flt:
        t1, t2 = ms_of(flt[1]), ms_of(flt.get(2, flt[1]))
        p(f"| float path ({flt[1].get('label', '')}) | {t1:.0f} | {t2:.0f} | {t1 / t2:.2f}x |")
    t1, t2 = th["ms"]["1"]["end_to_end"], th["ms"].get("2", th["ms"]["1"])["end_to_end"]
    p(f"| PyTorch fp32 | {t1:.0f} | {t2:.0f} | {t1 / t2:.2f}x |")
    peer_ms = {}
    for r in peers:
        peer_ms.setdefault(r["peer"], {})[r["threads"]] = r
    for name, by_t in peer_ms.items():
        if 1 in by_t:
            t1, t2 = by_t[1]["ms"], by_t.get(2, by_t[1])["ms"]
            p(f"| {name} | {t1:.0f} | {t2:.0f} | {t1 / t2:.2f}x |")
    p("")
    if peers:
        p("ONNX Runtime runs a plain `torch.onnx.export` of the PyTorch reference decoder "
          "(bench/peers/onnx_export.py: opset 17; the token positional-encoding MLP, the layers "
          "and every layer's heads; the box correction and decode left out), with its default "
          "graph optimisation (`ORT_ENABLE_ALL`), `intra_op_num_threads` = the thread count; the "
          "int8 graph is its own `quantize_static` (QDQ, per-channel int8 weights, int8 "
          "activations, MinMax calibration on the same calibration frame as `vedet-convert`, "
          "MatMul and Gemm only: bench/peers/ort_quantize.py). OpenVINO reads the same ONNX file "
          "(CPU plugin, `PERFORMANCE_HINT` LATENCY, `INFERENCE_NUM_THREADS` = the thread count, "
          "inference precision pinned to f32: it would otherwise run bf16 where the CPU has it); its "
          "int8 graph is NNCF's `nncf.quantize` (model type TRANSFORMER) on the same calibration "
          "frame (bench/peers/ov_decoder.py). " +
          ("PyTorch 2 (PyPI's wheel, in its own environment) runs the reference module itself, the "
           "same forward as the export (bench/peers/torch2_decoder.py): fp32 with every attention "
           "through `F.scaled_dot_product_attention` (nn.MultiheadAttention's own forward calls it; "
           "the script checks that it does and which CPU kernel runs: the flash-attention one), and "
           "dynamic int8, `quantize_dynamic` of every nn.Linear (the positional-encoding MLPs, FFNs and "
           "heads: int8 weights, inputs quantised per call on the x86 engine; the attention's "
           "projections stay fp32, as quantize_dynamic leaves nn.MultiheadAttention's). "
           if any(r["peer"].startswith("PyTorch 2") for r in peers) else "") +
          (f"LiteRT (ai-edge-litert {a.litert_version or ''}) runs the same module converted by "
           "litert-torch: `torch.export`, then the LiteRT converter, no TensorFlow involved "
           "(bench/peers/litert_decoder.py; the query encoding held as a constant, as the ONNX export "
           "folds it). The interpreter runs with ai-edge-litert's default op resolver, which applies "
           "the XNNPACK delegate (the script checks that it takes the graph: on the released model "
           "only the key-padding mask's conversion to the additive mask, a reshape and a select of "
           "the bool input, and the three six-input concatenations that stack the layers' outputs "
           "stay on LiteRT's own kernels), `num_threads` = the thread count. Its int8 model is "
           "ai-edge-quantizer's dynamic int8 of the FULLY_CONNECTED ops only "
           "(per-channel int8 weights, MinMax, no calibration; activations quantised per call by "
           "XNNPACK); the attention's BATCH_MATMULs stay fp32. "
           if any(r["peer"].startswith("LiteRT") for r in peers) else "") +
          "Each is checked against PyTorch "
          "on the frame before it is timed (largest difference of the outputs over their RMS): " +
          "; ".join(f"{r['peer']} {r['threads']} thr: cls {r['max_diff_over_rms']['cls']:.1e}, "
                    f"box code {r['max_diff_over_rms']['reg']:.1e}" for r in peers if r["threads"] == 1) +
          ". Like the PyTorch row, these graphs compute the token positional encoding of both "
          f"frames in every frame (PyTorch's `pos_enc` stage, which also holds the query encoding: "
          f"{th['ms']['1']['pos_enc']:.0f} ms at 1 thread in this run); this runtime's int8 and float "
          "paths hold the current frame's as a table of the fixed rig and compute only the past "
          "frame's. Median of 3 runs after a warm-up; ranges: " +
          "; ".join(f"{r['peer']} {r['threads']} thr {r['min_ms']:.0f}-{r['max_ms']:.0f} ms" for r in peers) + ".")
        p("")
    if a.arm_mca:
        arm_mca_section(p, a.arm_mca, gemm, att)
    if a.peer_accuracy and a.vedet_accuracy:
        pa = json.load(open(a.peer_accuracy))
        va = json.load(open(a.vedet_accuracy))
        p("## int8 accuracy on the trained synthetic model")
        p("")
        p(f"The trained synthetic VEDet (models/synthetic) on its {pa['frames']} committed validation "
          "frames, scored by `vedet-eval` against their ground truth; each int8 path calibrated on the "
          "model's 8 calibration frames; agreement = the fraction of the fp32 detections (score >= "
          "0.3) that the int8 path also makes (same class, centre within 0.5 m; vedet-drift's rule; "
          "for the peers against PyTorch fp32 on the same inputs, for this runtime against its "
          "float path).")
        p("")
        p("| runtime | mAP | NDS | agreement with fp32 |")
        p("|---|---|---|---|")
        ev = va["eval"]
        p(f"| PyTorch fp32 (reference) | {ev['torch']['mAP']:.4f} | {ev['torch']['NDS']:.4f} | - |")
        p(f"| vedet-rt float path | {ev['float']['mAP']:.4f} | {ev['float']['NDS']:.4f} | - |")
        p(f"| **vedet-rt int8** (`vedet-convert` defaults) | **{ev['int8']['mAP']:.4f}** | "
          f"**{ev['int8']['NDS']:.4f}** | {100 * va['agreement']['matched_fraction']:.1f}% |")
        ver = a.ort_version or ""
        ov = a.ov_version or ""
        lt = (a.litert_version or "").split(" /")[0]
        for key, name in (("fp32", f"ONNX Runtime {ver} fp32"),
                          ("int8_all", f"ONNX Runtime {ver} int8, every operator type quantised"),
                          ("int8_matmul", f"ONNX Runtime {ver} int8, MatMul and Gemm only"),
                          ("ov_fp32", f"OpenVINO {ov.split(' /')[0]} fp32"),
                          ("ov_int8", f"OpenVINO {ov} int8"),
                          ("torch2_int8", f"PyTorch {a.torch2_version or '2'} dynamic int8 (no calibration)"),
                          ("litert_fp32", f"LiteRT {lt} fp32 (XNNPACK)"),
                          ("litert_int8", f"LiteRT {lt} dynamic int8, FULLY_CONNECTED only (no calibration)")):
            if key in pa:
                r = pa[key]
                p(f"| {name} | {r['mAP']:.4f} | {r['NDS']:.4f} | "
                  f"{100 * r['agreement']['matched_fraction']:.1f}% |")
        p("")
        p("ONNX Runtime's default int8 (every operator type it quantises) also quantises the "
          "cross-attention's additive key-padding mask (`-inf` at the padded cells) and the masked "
          "scores: MinMax calibration gives both a scale of infinity (the `QuantizeLinear` scales "
          "of `attn/Where_1` and `attn/Add_3` in every layer), and the attention is lost. With only "
          "MatMul and Gemm quantised (the rest in fp32) it keeps most of the accuracy." +
          (" ai-edge-quantizer's default dynamic recipe (`dynamic_wi8_afp32`, every op type it "
           "supports) also quantises the BATCH_MATMULs with a constant operand (the first layer's "
           "self-attention: the query content starts at zero, so its keys and values are constants), "
           "and the decoder's outputs under XNNPACK are NaN; with only FULLY_CONNECTED quantised "
           "it keeps the accuracy above." if "litert_int8" in pa else ""))
        p("")
    if best:
        p(f"Stages of the int8 decoder ({best}) and the float path, ms per frame:")
        p("")
        stages = [("quantise features", "quantize_ms", None), ("past frame's positional encoding", "pe_ms", "pe_ms"),
                  ("token projections (K, V)", "token_proj_ms", None),
                  ("query-side projections", "query_proj_ms", None), ("attention", "attn_ms", "attn_ms"),
                  ("FFN", "ffn_ms", "ffn_ms"), ("adds, LayerNorms", "norms_ms", "norms_ms"),
                  ("heads and decode", "heads_ms", "heads_ms")]
        p("| stage | int8 1 thr | int8 2 thr | float 1 thr | float 2 thr |")
        p("|---|---|---|---|---|")
        for name, ik, fk in stages:
            c = [f"{dec[(best, t)].get(ik, 0):.1f}" if (best, t) in dec else "-" for t in (1, 2)]
            c += [f"{flt[t][fk]:.1f}" if fk and t in flt and fk in flt[t] else "-" for t in (1, 2)]
            p(f"| {name} | " + " | ".join(c) + " |")
        if 1 in flt:
            p(f"| float: all projections | - | - | {flt[1]['proj_ms']:.1f} | "
              f"{flt.get(2, flt[1])['proj_ms']:.1f} |")
        p("")

    # ---- memory
    p("## Memory")
    p("")
    import torch  # only here: the checkpoint's fp32 decoder weights
    sd = torch.load(a.checkpoint, map_location="cpu")
    sd = sd.get("state_dict", sd)
    dec_bytes = sum(v.numel() * 4 for k, v in sd.items()
                    if not k.startswith(("img_backbone.", "img_neck.")) and hasattr(v, "numel"))
    model_bytes = os.path.getsize(a.model)
    p(f"- Model file (int8): {model_bytes / 2**20:.1f} MiB; the checkpoint's decoder weights in "
      f"fp32: {dec_bytes / 2**20:.1f} MiB (ratio {model_bytes / dec_bytes:.2f}; the file also "
      "holds the rig's tables: the current frame's token encoding and the query encoding).")
    if best and (best, 1) in dec:
        p(f"- Arena (activations plus per-worker scratch): {dec[(best, 1)]['arena_MiB']:.1f} MiB "
          f"with 1 thread, {dec.get((best, 2), dec[(best, 1)])['arena_MiB']:.1f} MiB with 2.")
    p(f"- Peak resident memory of `vedet-run --model` (one frame, all cores, including the "
      f"mapped model file and the float input features): {rss['vedet_run_int8_max_rss_kib'] / 1024:.0f} MiB.")
    conv = open(a.convert).read().strip().splitlines()
    p("- Converter summary (first lines):")
    p("")
    p("```")
    for line in conv[:6]:
        p(line)
    p("```")
    p("")
    open(a.out, "w").write("\n".join(out) + "\n")

    # ---- plot
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8))
    shapes = sorted(gemm)
    labels = [f"{s}\n{k}" for k, s in shapes]
    series = [(f"int8 {best}", [gemm[ks].get(best, (0,))[0] for ks in shapes])] if best else []
    series += [("PyTorch dynamic int8", [peer.get(("torch_dynamic_int8", s, 1), 0) for _, s in shapes]),
               ("XNNPACK qs8", [peer.get(("xnnpack_qs8", s, 1), 0) for _, s in shapes]),
               ("PyTorch fp32", [peer.get(("torch_fp32", s, 1), 0) for _, s in shapes])]
    w = 0.8 / len(series)
    for i, (name, vals) in enumerate(series):
        axes[0].bar([x + i * w for x in range(len(shapes))], vals, w, label=name)
    if best:
        axes[0].axhline(peaks[best], color="k", ls="--", lw=1, label=f"{best} peak")
    axes[0].set_xticks([x + 0.4 - w / 2 for x in range(len(shapes))])
    axes[0].set_xticklabels(labels, fontsize=6)
    axes[0].set_ylabel("GOPS, one thread")
    axes[0].set_title("GEMMs on the decoder's shapes")
    axes[0].legend(fontsize=7)
    names, t1s, t2s = [], [], []
    for be in backends:
        if (be, 1) in dec:
            names.append(f"int8 {be}")
            t1s.append(ms_of(dec[(be, 1)]))
            t2s.append(ms_of(dec.get((be, 2), dec[(be, 1)])))
    if 1 in flt:
        names.append("float path")
        t1s.append(ms_of(flt[1]))
        t2s.append(ms_of(flt.get(2, flt[1])))
    names.append("PyTorch fp32")
    t1s.append(th["ms"]["1"]["end_to_end"])
    t2s.append(th["ms"].get("2", th["ms"]["1"])["end_to_end"])
    for name, by_t in peer_ms.items():
        if 1 in by_t:
            names.append(name.replace("ONNX Runtime", "ORT").split(" (")[0])
            t1s.append(by_t[1]["ms"])
            t2s.append(by_t.get(2, by_t[1])["ms"])
    xs = range(len(names))
    axes[1].bar([x - 0.2 for x in xs], t1s, 0.4, label="1 thread")
    axes[1].bar([x + 0.2 for x in xs], t2s, 0.4, label="2 threads")
    axes[1].set_xticks(list(xs))
    axes[1].set_xticklabels(names, fontsize=8, rotation=15)
    axes[1].set_ylabel("ms per frame")
    axes[1].set_yscale("log")
    axes[1].set_title("Whole decoder per frame")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(a.plot, dpi=110)


if __name__ == "__main__":
    main()
