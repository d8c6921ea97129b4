#!/usr/bin/env python3
"""Times PyTorch's fp32 nn.Linear and its dynamic int8 Linear (torch.ao.quantization.
quantize_dynamic, oneDNN engine) on GEMM shapes, for scripts/compare_peers.sh.

    /usr/bin/python3 bench/peers/torch_linear.py --threads 1 --repeats 5 24000x256x256 ...

Prints one JSON object per shape and kind: {"kind": "torch_fp32" | "torch_dynamic_int8",
"shape": "MxKxN", "threads": N, "ms": median, "gops": 2MKN / time}. Run it with
OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE unset (the script refuses otherwise): on this machine
they make OpenBLAS pick a slow kernel.
"""
import argparse
import json
import os
import sys
import time

import torch


def median_ms(fn, repeats):
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    ts.sort()
    return ts[len(ts) // 2]


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("shapes", nargs="+")
    a = p.parse_args()
    for v in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"):
        if v in os.environ:
            sys.exit(f"torch_linear.py: unset {v} for this command (it slows OpenBLAS down here)")
    torch.set_num_threads(a.threads)
    torch.backends.quantized.engine = "onednn"
    torch.manual_seed(0)
    for s in a.shapes:
        m, k, n = (int(x) for x in s.split("x"))
        lin = torch.nn.Linear(k, n)
        x = torch.randn(m, k)
        qlin = torch.ao.quantization.quantize_dynamic(torch.nn.Sequential(lin), {torch.nn.Linear},
                                                      dtype=torch.qint8)
        with torch.inference_mode():
            for kind, mod in (("torch_fp32", lin), ("torch_dynamic_int8", qlin)):
                ms = median_ms(lambda: mod(x), a.repeats)
                print(json.dumps({"kind": kind, "shape": s, "threads": a.threads, "ms": round(ms, 4),
                                  "gops": round(2.0 * m * k * n / (ms * 1e6), 2)}))
                sys.stdout.flush()


if __name__ == "__main__":
    main()
