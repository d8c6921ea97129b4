"""The PyTorch reference decoder (tests/reference/vedet_ref.py) under PyTorch 2.x: fp32, with its
attention through torch.nn.functional.scaled_dot_product_attention, and dynamic int8
(torch.ao.quantization.quantize_dynamic of every nn.Linear, qint8). Runs in its own virtual
environment (build/torch2-venv, scripts/compare_peers.sh creates it), not in the tests.

usage:
  build/torch2-venv/bin/python bench/peers/torch2_decoder.py --dir DIR --config CFG.json \\
      --checkpoint CKPT [--variants fp32 int8] [--threads 1 2] [--repeats 3]
  build/torch2-venv/bin/python bench/peers/torch2_decoder.py --dir DIR --config CFG.json \\
      --checkpoint CKPT --variants int8 --run-frames [--label torch2_int8]

DIR is bench/peers/onnx_export.py's output: the peers' inputs (inputs.npz) and the PyTorch fp32
outputs on them (reference.npz), computed from the same checkpoint. The module timed is the one
onnx_export.py exports (the head's forward: the token positional-encoding MLP, the query
encoding, the layers and every layer's heads), so the rows compare with the ONNX Runtime and
OpenVINO ones. Prints one JSON line per variant and thread count (bench/peers/peer_timing.py:
median and range of --repeats runs after one warm-up, and the largest difference of the class
logits and the box code from reference.npz, relative to their RMS). Thread counts are set with
torch.set_num_threads (OMP_NUM_THREADS is set to the largest before torch loads).

Before timing, the script checks that every attention of the module goes through
F.scaled_dot_product_attention (nn.MultiheadAttention's fast path does not apply: query, key and
value are different tensors, so its forward calls SDPA with the key-padding mask as a float
mask) and prints the CPU kernel the profiler sees to stderr. Dynamic int8 quantises the nn.Linear
modules (positional-encoding MLPs, FFNs, heads); nn.MultiheadAttention's packed input projection
and its out_proj (a NonDynamicallyQuantizableLinear) stay fp32, as quantize_dynamic leaves them.

--run-frames: instead of timing, run every DIR/frames/<name>.npz (2 threads) with the one variant
and write DIR/out_<label>/<name>.npz (cls, reg), for bench/peers/peer_accuracy.py.
"""

import argparse
import json
import os
import sys
import warnings
from collections import Counter

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "tests", "reference"))

LABELS = {"fp32": "fp32 (SDPA)", "int8": "dynamic int8"}


def parse(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dir", required=True, help="onnx_export.py's output directory")
    p.add_argument("--config", required=True)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--variants", nargs="+", choices=sorted(LABELS), default=["fp32", "int8"])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--run-frames", action="store_true")
    p.add_argument("--label", help="--run-frames: output directory DIR/out_<label> (torch2_<variant>)")
    a = p.parse_args(argv)
    if a.run_frames and len(a.variants) != 1:
        p.error("--run-frames takes one variant")
    return a


def main(argv=None):
    a = parse(argv)
    threads = [2] if a.run_frames else a.threads
    # Read when torch loads: OpenMP's pool size, and the log level of the profiler (kineto), which
    # otherwise logs its start and stop and that it found no GPU.
    os.environ["OMP_NUM_THREADS"] = str(max(threads))
    os.environ.setdefault("KINETO_LOG_LEVEL", "6")
    import perf_env  # noqa: F401  (malloc settings; before torch)
    import numpy as np
    import torch
    import vedet_ref as ref
    from onnx_export import HeadGraph
    from peer_timing import check_and_time

    version = torch.__version__.split("+")[0]
    cfg = ref.load_config(a.config)
    fp32 = HeadGraph(ref.load_model(a.checkpoint, cfg).pts_bbox_head).eval()

    def model(variant):
        if variant == "fp32":
            return fp32
        with warnings.catch_warnings():
            # torch.ao.quantization is deprecated in favour of torchao; still the documented
            # one-call dynamic int8 of torch itself.
            warnings.simplefilter("ignore")
            q = torch.ao.quantization.quantize_dynamic(fp32, {torch.nn.Linear}, dtype=torch.qint8)
        mods = list(q.modules())
        n_q = sum(isinstance(m, torch.ao.nn.quantized.dynamic.Linear) for m in mods)
        left = Counter(type(m).__name__ for m in mods if isinstance(m, torch.nn.Linear))
        print(f"torch2_decoder: dynamic int8 ({torch.backends.quantized.engine} engine): {n_q} Linear "
              f"quantised; fp32: " + ", ".join(f"{n} {k}" for k, n in sorted(left.items())) +
              f", the packed in_proj of {sum(isinstance(m, torch.nn.MultiheadAttention) for m in mods)} "
              "attentions", file=sys.stderr)
        return q

    def run(m, x):
        with torch.no_grad():
            cls, reg = m(x["memory"], x["token_encoding"], x["key_padding_mask"])
        return {"cls": cls.numpy(), "reg": reg.numpy()}

    def load(path):
        return {k: torch.from_numpy(v) for k, v in np.load(path).items()}

    def check_sdpa(m, x):
        """Every attention goes through F.scaled_dot_product_attention; returns the CPU kernels."""
        calls = []
        sdpa = torch.nn.functional.scaled_dot_product_attention

        def counted(*args, **kw):
            calls.append(1)
            return sdpa(*args, **kw)

        # nn.MultiheadAttention's forward calls it through torch.nn.functional's global name.
        torch.nn.functional.scaled_dot_product_attention = counted
        try:
            with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
                run(m, x)
        finally:
            torch.nn.functional.scaled_dot_product_attention = sdpa
        want = 2 * cfg["num_layers"]
        if len(calls) != want:
            sys.exit(f"torch2_decoder: {len(calls)} calls of F.scaled_dot_product_attention, expected "
                     f"{want}: the attention does not go through SDPA in torch {torch.__version__}")
        return sorted({e.name for e in prof.events() if "scaled_dot_product" in e.name and
                       e.name != "aten::scaled_dot_product_attention"})

    if a.run_frames:
        torch.set_num_threads(2)
        variant = a.variants[0]
        m = model(variant)
        label = a.label or f"torch2_{variant}"
        out_dir = os.path.join(a.dir, "out_" + label)
        os.makedirs(out_dir, exist_ok=True)
        names = sorted(f for f in os.listdir(os.path.join(a.dir, "frames")) if f.endswith(".npz"))
        for f in names:
            y = run(m, load(os.path.join(a.dir, "frames", f)))
            np.savez(os.path.join(out_dir, f), cls=y["cls"], reg=y["reg"])
        print(json.dumps({"peer": f"PyTorch {version} {LABELS[variant]}", "frames": len(names),
                          "out": out_dir}))
        return 0

    x = load(os.path.join(a.dir, "inputs.npz"))
    want = np.load(os.path.join(a.dir, "reference.npz"))
    kernels = check_sdpa(fp32, x)
    print(f"torch2_decoder: torch {torch.__version__}, CUDA initialised: {torch.cuda.is_initialized()}; "
          f"attention: {2 * cfg['num_layers']} calls of F.scaled_dot_product_attention, CPU kernel "
          f"{', '.join(kernels) or 'none seen'}", file=sys.stderr)
    for variant in a.variants:
        m = model(variant)
        for t in a.threads:
            torch.set_num_threads(t)
            check_and_time(f"PyTorch {version} {LABELS[variant]}", t, lambda: run(m, x), want, a.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
