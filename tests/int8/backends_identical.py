#!/usr/bin/env python3
"""Every int8 backend this CPU runs gives the scalar kernels' dumps and detections byte for byte,
at 1 and 2 threads, on the fixture model (tests/int8/bad_model_inputs.py make).

    backends_identical.py --vedet-run EXE --work DIR [--model NAME] [--emulator targets/qemu-aarch64-run]

NAME: the fixture model in DIR (tiny.vdet: every int16 group and smoothing; tiny_defaults.vdet:
the converter's defaults; tiny_qk8.vdet: the defaults with --qk-bits 8; images.vdet: the
synthetic model with its image network).

Exit 1 on the first difference (naming the backend, thread count and file); prints which
backends ran and which were skipped (not on this CPU). A backend the CPU lacks, and an unknown
name, must be refused by vedet-run with exit 1 and one line naming it."""
import argparse
import filecmp
import os
import shlex
import subprocess
import sys

DUMPS = ["key_pos", "query_pos", "layer_out", "head_cls", "head_box"]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--vedet-run", required=True)
    p.add_argument("--work", required=True)
    p.add_argument("--emulator", default="")
    p.add_argument("--model", default="tiny.vdet")
    p.add_argument("--images-dir", default="", help="the frame as camera images (a model with an image network)")
    a = p.parse_args()
    run = shlex.split(a.emulator) + [a.vedet_run]
    case = os.path.join(a.work, "case")
    if a.images_dir:
        args = ["--model", os.path.join(a.work, a.model), "--images-dir", a.images_dir]
    else:
        args = ["--model", os.path.join(a.work, a.model), "--features", os.path.join(case, "features.npy"),
                "--prev-features", os.path.join(case, "prev_features.npy"),
                "--motion", os.path.join(case, "motion.json")]
    listing = subprocess.run(run + ["--list-backends"], check=True, capture_output=True, text=True).stdout
    here = [l.split()[0] for l in listing.splitlines() if "runs on this CPU" in l]
    skipped = [l.split()[0] for l in listing.splitlines() if l.strip() and "runs on this CPU" not in l]
    if "scalar" not in here:
        sys.exit("backends_identical: the scalar backend is missing from --list-backends")
    out = os.path.join(a.work, "backends_" + os.path.splitext(a.model)[0])
    ref = None
    for be in ["scalar"] + [b for b in here if b != "scalar"]:
        for t in (1, 2):
            d = os.path.join(out, f"{be}_{t}")
            os.makedirs(d, exist_ok=True)
            r = subprocess.run(run + args + ["--backend", be, "--threads", str(t), "--out",
                                             os.path.join(d, "dets.json"), "--dump", d],
                               capture_output=True, text=True)
            if r.returncode != 0:
                sys.exit(f"backends_identical: {be} with {t} thread(s) failed: {r.stderr.strip()}")
            if ref is None:
                ref = d
                continue
            for f in ["dets.json"] + [x + ".npy" for x in DUMPS]:
                if not filecmp.cmp(os.path.join(ref, f), os.path.join(d, f), shallow=False):
                    sys.exit(f"backends_identical: {be} with {t} thread(s): {f} differs from the scalar kernels'")
    # A backend the CPU lacks is refused with one line naming it (exit 1), never run (no SIGILL).
    for be in skipped + ["no-such-backend"]:
        r = subprocess.run(run + args + ["--backend", be, "--out", os.path.join(out, "refused.json")],
                           capture_output=True, text=True)
        lines = [l for l in r.stderr.splitlines() if l.strip()]
        if r.returncode != 1 or len(lines) != 1 or be not in lines[0] or "--backend" not in lines[0]:
            sys.exit(f"backends_identical: --backend {be} on this CPU: expected exit 1 and one line naming it, "
                     f"got exit {r.returncode}: {r.stderr.strip()!r}")
    print(f"int8 backends byte-identical to scalar at 1 and 2 threads ({a.model}): {', '.join(here)}"
          + (f"; not on this CPU (skipped): {', '.join(skipped)}" if skipped else ""))


if __name__ == "__main__":
    main()
