#!/usr/bin/python3
"""Compare a vedet-rt run (--dump DIR, --out DETS.json) with a case's golden outputs.

usage:
  /usr/bin/python3 tests/reference/compare.py --golden CASE/golden --dump DUMPDIR \
      [--dets DETS.json] [--rtol 1e-4] [--box-tol 1e-3]

Tensors (key_pos, query_pos, layer_out, head_cls, head_box; every one the golden dir holds):
shapes must match and max|a - b| / RMS(golden) <= rtol. head_box mixes metres (cx, cy, cz, RMS
~30) with unit-scale channels (log sizes, sin, cos), so it is judged per code channel, each
against its own RMS (the whole-tensor figure is printed too).

Detections: the golden detections whose score exceeds the score of the last kept golden
detection by more than --margin (scores near the cut may legitimately swap) must appear in the
run's output with the same (label_index, query), the same label, the score within --score-tol,
centre and size within --box-tol metres, yaw within --yaw-tol rad (mod 2 pi; the tolerance grows
as 1/r when the box's (sin, cos) has a small norm r, where atan2 is ill-conditioned) and
velocity within --box-tol m/s; and vice versa. The run's detections must be sorted by
descending score.

Exit status 0 when everything passes, 1 otherwise (the first failures are listed).
"""

import argparse
import json
import math
import os
import sys

import numpy as np

TENSORS = ["key_pos", "query_pos", "layer_out", "head_cls", "head_box"]
CODE = ["cx", "cy", "log_w", "log_l", "cz", "log_h", "sin", "cos", "vx", "vy"]


def relative_error(a, b):
    """max|a - b| / RMS(b), and max|a - b| (inf when anything is not finite)."""
    a = a.astype(np.float64)
    b = b.astype(np.float64)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return math.inf, math.inf
    diff = float(np.max(np.abs(a - b))) if a.size else 0.0
    rms = float(np.sqrt(np.mean(b * b))) if b.size else 0.0
    if rms == 0.0:
        return (0.0 if diff == 0.0 else math.inf), diff
    return diff / rms, diff


def compare_tensors(golden_dir, dump_dir, rtol, failures):
    checked = 0
    for name in TENSORS:
        gpath = os.path.join(golden_dir, name + ".npy")
        if not os.path.exists(gpath):
            continue
        checked += 1
        dpath = os.path.join(dump_dir, name + ".npy")
        if not os.path.exists(dpath):
            failures.append(f"{name}: {dpath} missing")
            print(f"  {name:10s} missing in the dump")
            continue
        g, d = np.load(gpath), np.load(dpath)
        if g.shape != d.shape:
            failures.append(f"{name}: shape {list(d.shape)}, golden {list(g.shape)}")
            print(f"  {name:10s} shape {list(d.shape)} != golden {list(g.shape)}  FAIL")
            continue
        rel, diff = relative_error(d, g)
        ok = rel <= rtol
        note = ""
        if name == "head_box":
            worst = None
            for c in range(g.shape[-1]):
                crel, cdiff = relative_error(d[..., c], g[..., c])
                if worst is None or crel > worst[1]:
                    worst = (c, crel, cdiff)
                if crel > rtol:
                    ok = False
                    failures.append(f"head_box channel {CODE[c] if c < len(CODE) else c}: "
                                    f"max|diff|/rms = {crel:.3g} > {rtol:g} (max |diff| {cdiff:.3g})")
            note = f"  worst channel {CODE[worst[0]]}: {worst[1]:.3g} (max |diff| {worst[2]:.3g})"
        elif not ok:
            failures.append(f"{name}: max|diff|/rms = {rel:.3g} > {rtol:g} (max |diff| {diff:.3g})")
        print(f"  {name:10s} {str(list(g.shape)):18s} max|diff|/rms {rel:9.3g}  max|diff| {diff:9.3g}"
              f"{note}  {'ok' if ok else 'FAIL'}")
    return checked


def angle_diff(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def detection_problem(d):
    if not isinstance(d, dict):
        return "not an object"
    for key, n in (("center", 3), ("size", 3), ("velocity", 2)):
        v = d.get(key)
        if not (isinstance(v, list) and len(v) == n and all(isinstance(x, (int, float)) for x in v)):
            return f"{key} must be {n} numbers"
    for key in ("label_index", "query"):
        if not isinstance(d.get(key), int):
            return f"{key} must be an integer"
    for key in ("score", "yaw"):
        if not isinstance(d.get(key), (int, float)):
            return f"{key} must be a number"
    return None


def compare_dets(golden_dir, dets_path, a, failures):
    with open(os.path.join(golden_dir, "dets.json")) as f:
        golden = json.load(f)["detections"]
    try:
        with open(dets_path) as f:
            run = json.load(f)["detections"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        failures.append(f"{dets_path}: cannot read detections ({e})")
        return 0, 0
    valid = []
    for i, d in enumerate(run):
        problem = detection_problem(d)
        if problem:
            failures.append(f"{dets_path}: detection {i}: {problem}")
        else:
            valid.append(d)
    run = valid
    sincos = None
    box_path = os.path.join(golden_dir, "head_box.npy")
    if os.path.exists(box_path):
        sincos = np.load(box_path)[-1][:, 6:8].astype(np.float64)

    for i in range(1, len(run)):
        if run[i]["score"] > run[i - 1]["score"]:
            failures.append(f"detections not sorted by descending score at position {i}")
            break

    cut = golden[-1]["score"] if golden else -math.inf
    by_key_golden = {(d["label_index"], d["query"]): d for d in golden}
    by_key_run = {}
    for d in run:
        key = (d["label_index"], d["query"])
        if key in by_key_run:
            failures.append(f"detection (label_index {key[0]}, query {key[1]}) appears twice")
        by_key_run[key] = d

    def check_pair(g, r, key):
        where = f"detection (label_index {key[0]}, query {key[1]}, score {g['score']:.6f})"
        if r.get("label") != g["label"]:
            failures.append(f"{where}: label {r.get('label')!r}, golden {g['label']!r}")
        if abs(r["score"] - g["score"]) > a.score_tol:
            failures.append(f"{where}: score {r['score']:.6f}, golden {g['score']:.6f}")
        for field in ("center", "size", "velocity"):
            diff = max(abs(x - y) for x, y in zip(r[field], g[field]))
            if diff > a.box_tol:
                failures.append(f"{where}: {field} {r[field]}, golden {g[field]} (max |diff| {diff:.3g})")
        tol = a.yaw_tol
        if sincos is not None:
            norm = float(np.hypot(*sincos[key[1]]))
            tol = a.yaw_tol * max(1.0, 1.0 / max(norm, 1e-12))
        if angle_diff(r["yaw"], g["yaw"]) > tol:
            failures.append(f"{where}: yaw {r['yaw']:.6f}, golden {g['yaw']:.6f} (tol {tol:.3g})")

    required, matched = 0, 0
    for g in golden:
        if g["score"] <= cut + a.margin:
            continue
        required += 1
        key = (g["label_index"], g["query"])
        r = by_key_run.get(key)
        if r is None:
            failures.append(f"golden detection (label_index {key[0]}, query {key[1]}, score {g['score']:.6f}) "
                            f"missing from the run")
            continue
        matched += 1
        check_pair(g, r, key)
    for r in run:
        if r["score"] <= cut + a.margin:
            continue
        key = (r["label_index"], r["query"])
        g = by_key_golden.get(key)
        if g is None:
            failures.append(f"run detection (label_index {key[0]}, query {key[1]}, score {r['score']:.6f}) "
                            f"not in the golden output")
        elif g["score"] <= cut + a.margin:
            check_pair(g, r, key)       # above the margin here, near the cut in the golden
    print(f"  detections: golden {len(golden)}, run {len(run)}, cut-off score {cut:.6f}, "
          f"{matched}/{required} golden detections above cut+margin matched")
    return required, matched


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--golden", required=True, help="the case's golden/ directory")
    p.add_argument("--dump", required=True, help="the run's --dump directory")
    p.add_argument("--dets", help="the run's detections JSON")
    p.add_argument("--rtol", type=float, default=1e-4)
    p.add_argument("--box-tol", type=float, default=1e-3)
    p.add_argument("--score-tol", type=float, default=1e-4)
    p.add_argument("--yaw-tol", type=float, default=1e-3)
    p.add_argument("--margin", type=float, default=1e-4)
    a = p.parse_args(argv)

    failures = []
    print(f"compare {a.dump} against {a.golden} (rtol {a.rtol:g}, box-tol {a.box_tol:g})")
    checked = compare_tensors(a.golden, a.dump, a.rtol, failures)
    if checked == 0:
        failures.append(f"{a.golden}: no golden tensors found")
    dets_note = "detections not checked"
    if a.dets:
        required, matched = compare_dets(a.golden, a.dets, a, failures)
        dets_note = f"{matched}/{required} detections matched"
    if failures:
        print(f"FAIL: {len(failures)} problem(s), {checked} tensors checked, {dets_note}")
        for line in failures[:12]:
            print("  - " + line)
        if len(failures) > 12:
            print(f"  ... and {len(failures) - 12} more")
        return 1
    print(f"PASS: {checked} tensors within rtol {a.rtol:g}, {dets_note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
