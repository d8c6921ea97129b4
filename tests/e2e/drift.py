#!/usr/bin/env python3
"""int8 drift of one generated case: convert with calibration frames distinct from the test
frame, then vedet-drift against the float path with thresholds.

Generates the case (random checkpoint, test frame, --calib-frames more frames from their own
random stream) with tests/reference/make_case.py unless it is already there, converts it with
vedet-convert, and runs vedet-drift --fail-below-sqnr DB --min-matched FRACTION --report DIR.
Run with /usr/bin/python3 (Debian's, with torch).
"""
import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
REF = os.path.join(ROOT, "tests", "reference")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True, help="directory with vedet-convert and vedet-drift")
    ap.add_argument("--work", required=True, help="the model and report go here")
    ap.add_argument("--case", default=None,
                    help="the generated case (default: --work); tests that share a case run serially")
    ap.add_argument("--config", required=True)
    ap.add_argument("--rig", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--calib-frames", type=int, default=8)
    ap.add_argument("--calib-method", default=None, help="default: vedet-convert's")
    ap.add_argument("--int16", default=None, help="vedet-convert --int16 (default: vedet-convert's)")
    ap.add_argument("--smooth", default=None, help="vedet-convert --smooth ALPHA")
    ap.add_argument("--min-sqnr", type=float, default=None, help="required unless --make-case-only")
    ap.add_argument("--min-matched", type=float, default=None, help="required unless --make-case-only")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--convert-args", default="", help="further vedet-convert flags, one string")
    ap.add_argument("--make-case-only", action="store_true",
                    help="only generate the case (the fixture of the tests that share it)")
    a = ap.parse_args()
    case = a.case or a.work
    os.makedirs(a.work, exist_ok=True)

    make = [sys.executable, os.path.join(REF, "make_case.py"), "--config", a.config, "--rig", a.rig,
            "--out", case, "--seed", str(a.seed), "--no-golden", "--calib-frames", str(a.calib_frames)]
    stamp = os.path.join(case, "made_with.json")
    if not (os.path.exists(stamp) and json.load(open(stamp)) == make[1:]):
        subprocess.run(make, check=True)
        json.dump(make[1:], open(stamp, "w"))
    if a.make_case_only:
        print(f"case {case}: made with {' '.join(make[1:])}")
        return 0
    if a.min_sqnr is None or a.min_matched is None:
        ap.error("--min-sqnr and --min-matched are required")
    two = json.load(open(a.config)).get("frames", 1) == 2
    calib = os.path.join(case, "calib")
    n = a.calib_frames
    model = os.path.join(a.work, "model.vdet")
    conv = [os.path.join(a.bin, "vedet-convert"), "--checkpoint", os.path.join(case, "checkpoint.pth"),
            "--config", a.config, "--rig", a.rig, "--out", model,
            "--calib"] + [os.path.join(calib, f"features_{i}.npy") for i in range(n)]
    if a.calib_method:
        conv += ["--calib-method", a.calib_method]
    if a.int16:
        conv += ["--int16", a.int16]
    if a.smooth:
        conv += ["--smooth", a.smooth]
    if two:
        conv += ["--calib-prev"] + [os.path.join(calib, f"prev_features_{i}.npy") for i in range(n)]
        conv += ["--calib-motion"] + [os.path.join(calib, f"motion_{i}.json") for i in range(n)]
    if a.threads:
        conv += ["--threads", str(a.threads)]
    conv += a.convert_args.split()
    print(" ".join(conv), flush=True)
    subprocess.run(conv, check=True, stdout=subprocess.DEVNULL)
    drift = [os.path.join(a.bin, "vedet-drift"), "--model", model,
             "--checkpoint", os.path.join(case, "checkpoint.pth"), "--config", a.config, "--rig", a.rig,
             "--features", os.path.join(case, "features.npy"),
             "--report", os.path.join(a.work, "report"),
             "--fail-below-sqnr", str(a.min_sqnr), "--min-matched", str(a.min_matched)]
    if two:
        drift += ["--prev-features", os.path.join(case, "prev_features.npy"),
                  "--motion", os.path.join(case, "motion.json")]
    if a.threads:
        drift += ["--threads", str(a.threads)]
    print(" ".join(drift), flush=True)
    return subprocess.run(drift).returncode


if __name__ == "__main__":
    sys.exit(main())
