"""What the peers' runners share: the check of a runtime's outputs against PyTorch's and the
timed runs, reported as one JSON line per thread count."""

import json
import statistics
import time

import numpy as np


def check_and_time(name, threads, run, want, repeats):
    """run() -> {"cls": ..., "reg": ...}; its first call is the warm-up and the check."""
    got = run()
    diff = {}
    for k in ("cls", "reg"):
        rms = float(np.sqrt(np.mean(want[k].astype(np.float64) ** 2)))
        diff[k] = float(np.max(np.abs(got[k] - want[k]))) / rms
    ms = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        ms.append((time.perf_counter() - t0) * 1e3)
    print(json.dumps({"peer": name, "threads": threads, "ms": statistics.median(ms),
                      "min_ms": min(ms), "max_ms": max(ms), "repeats": repeats,
                      "max_diff_over_rms": diff}), flush=True)
