#!/usr/bin/python3
"""The int8 model tests' case, and vedet-run --model on bad inputs. Run with /usr/bin/python3.

  bad_model_inputs.py make --vedet-convert EXE --work DIR
      (the CTest fixture) the tiny 2-frame case in DIR/case converted into DIR/tiny.vdet; a
      second case of the same configuration on another rig (other feature size) in DIR/other;
      the fuzzer's seed corpus (the model and a few truncations) in DIR/fuzz_seeds, an empty
      DIR/fuzz_corpus for what it finds and DIR/fuzz_artifacts for crashing inputs.
  bad_model_inputs.py check --vedet-run EXE --work DIR
      every bad model or input gives exit status 1 and exactly one line on stderr naming the
      file; nothing crashes.
"""
import argparse
import json
import os
import shutil
import struct
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
REFERENCE = os.path.join(ROOT, "tests", "reference")
CONFIG = os.path.join(ROOT, "models", "vedet_tiny_test.json")
RIG = os.path.join(ROOT, "models", "rigs", "nuscenes-scene0061-small.json")
OTHER_RIG = os.path.join(ROOT, "models", "rigs", "nuscenes-scene0061.json")
CALIB_FRAMES = 4


def make_case(out, rig, seed, calib_frames):
    """make_case.py into `out` unless it is there and newer than what it is made from."""
    stamp = os.path.join(out, "case.json")
    inputs = [CONFIG, rig] + [os.path.join(REFERENCE, f) for f in os.listdir(REFERENCE)
                              if f.endswith(".py")]
    if os.path.exists(stamp) and all(os.path.getmtime(stamp) >= os.path.getmtime(f) for f in inputs):
        return
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, os.path.join(REFERENCE, "make_case.py"), "--config", CONFIG,
           "--rig", rig, "--out", out, "--seed", str(seed), "--no-golden"]
    if calib_frames:
        cmd += ["--calib-frames", str(calib_frames)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def make(a):
    w = a.work
    os.makedirs(w, exist_ok=True)
    case = os.path.join(w, "case")
    make_case(case, RIG, 5, CALIB_FRAMES)
    make_case(os.path.join(w, "other"), OTHER_RIG, 6, 0)
    calib = os.path.join(case, "calib")
    frames = range(CALIB_FRAMES)
    model = os.path.join(w, "tiny.vdet")
    tmp = model + ".tmp"
    # Converted every time: the converter may have changed since the last run. tiny.vdet with
    # every int16 group (int16 query-side, token-side and head weights, box-branch hidden
    # activations) and token-side smoothing, so that the loader tests and the ARM / x86
    # byte-identity checks cover both weight types and the smoothed entry; tiny_defaults.vdet with
    # vedet-convert's defaults (int8 token side: the dual K GEMM, unsmoothed entry) for the same
    # byte-identity checks, and tiny_qk8.vdet (below).
    common = ["--checkpoint", os.path.join(case, "checkpoint.pth"), "--config", CONFIG, "--rig", RIG,
              "--calib"] + [os.path.join(calib, f"features_{i}.npy") for i in frames] + \
             ["--calib-prev"] + [os.path.join(calib, f"prev_features_{i}.npy") for i in frames] + \
             ["--calib-motion"] + [os.path.join(calib, f"motion_{i}.json") for i in frames]
    defaults = os.path.join(w, "tiny_defaults.vdet")
    subprocess.run([a.vedet_convert, "--quiet"] + common + ["--out", defaults + ".tmp"], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.replace(defaults + ".tmp", defaults)
    # tiny_qk8.vdet: the defaults with 8-bit attention queries and keys (their own byte kernels).
    qk8 = os.path.join(w, "tiny_qk8.vdet")
    subprocess.run([a.vedet_convert, "--quiet", "--qk-bits", "8"] + common + ["--out", qk8 + ".tmp"],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.replace(qk8 + ".tmp", qk8)
    subprocess.run([a.vedet_convert, "--quiet", "--int16",
                    "box-hidden,query-weights,token-weights,head-weights", "--smooth", "0.5"] + common +
                   ["--out", tmp], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.replace(tmp, model)
    # images.vdet: the trained synthetic model with its image network (--calib-images on four
    # rendered frames), and one more frame's camera images in images_frame/. As a single-frame
    # model whatever the bundled configuration says (its weights do not depend on the frame
    # count): the tests of the camera-image entry run one frame's images.
    syn = os.path.join(ROOT, "models", "synthetic")
    with open(os.path.join(syn, "vedet_synthetic.json")) as f:
        single = dict(json.load(f), frames=1)
    single_config = os.path.join(w, "synthetic_single_frame.json")
    with open(single_config, "w") as f:
        json.dump(single, f)
    pngs = []
    for seed in (2000, 2001, 2002, 2003, 1000):
        d = os.path.join(w, "images_frame" if seed == 1000 else f"images_calib_{seed}")
        subprocess.run([sys.executable, os.path.join(syn, "generate.py"), "--seed", str(seed), "--png", d],
                       check=True, stdout=subprocess.DEVNULL)
        pngs.append(d)
    images_model = os.path.join(w, "images.vdet")
    subprocess.run([a.vedet_convert, "--quiet", "--checkpoint", os.path.join(syn, "checkpoint.pth"),
                    "--config", single_config, "--rig", os.path.join(syn, "rig.json"),
                    "--calib-images"] + pngs[:4] + ["--out", images_model + ".tmp"], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.replace(images_model + ".tmp", images_model)
    data = open(model, "rb").read()
    seeds = os.path.join(w, "fuzz_seeds")
    shutil.rmtree(seeds, ignore_errors=True)
    os.makedirs(seeds)
    open(os.path.join(seeds, "model.vdet"), "wb").write(data)
    open(os.path.join(seeds, "images.vdet"), "wb").write(open(images_model, "rb").read())
    for n in (0, 8, 64, 4096, len(data) // 2, len(data) - 64, len(data) - 1):
        open(os.path.join(seeds, f"truncated_{n}.vdet"), "wb").write(data[:n])
    corpus = os.path.join(w, "fuzz_corpus")
    shutil.rmtree(corpus, ignore_errors=True)
    os.makedirs(corpus)
    os.makedirs(os.path.join(w, "fuzz_artifacts"), exist_ok=True)
    print(f"made {model} ({len(data)} bytes) and the cases in {w}")
    return 0


# ---- the checks --------------------------------------------------------------------------------

failures = []


def check(name, exe, args, want_rc, needles):
    r = subprocess.run([exe] + args, capture_output=True, text=True, timeout=120)
    lines = r.stderr.strip().splitlines()
    first = lines[0] if lines else ""
    ok = r.returncode == want_rc and all(n in first for n in needles)
    if want_rc == 1:
        ok = ok and len(lines) == 1
    print(f"{'ok  ' if ok else 'FAIL'} {name}: exit {r.returncode}: {first}")
    if not ok:
        if len(lines) > 1:
            print("     stderr: " + "\n             ".join(lines[:8]))
        failures.append(name)


def field_offset(data, table, slot):
    """Byte offset of a table's field (vtable slot 4, 6, ...) by the flatbuffers layout."""
    vtable = table - struct.unpack_from("<i", data, table)[0]
    vsize = struct.unpack_from("<H", data, vtable)[0]
    field = struct.unpack_from("<H", data, vtable + slot)[0] if slot < vsize else 0
    return table + field if field else None


def sub_table(data, table, slot):
    at = field_offset(data, table, slot)
    return at + struct.unpack_from("<I", data, at)[0] if at is not None else None


def patched(data, at, fmt, value):
    return data[:at] + struct.pack(fmt, value) + data[at + struct.calcsize(fmt):]


def check_all(a):
    import numpy as np

    w = a.work
    exe = a.vedet_run
    case = os.path.join(w, "case")
    model = os.path.join(w, "tiny.vdet")
    feats = os.path.join(case, "features.npy")
    prev = os.path.join(case, "prev_features.npy")
    motion = os.path.join(case, "motion.json")
    bad = os.path.join(w, "bad")
    shutil.rmtree(bad, ignore_errors=True)
    os.makedirs(bad)
    out = os.path.join(bad, "dets.json")

    def args(m=model, features=feats, prev_features=prev, motion_file=motion):
        return ["--model", m, "--features", features, "--prev-features", prev_features,
                "--motion", motion_file, "--out", out, "--threads", "1"]

    check("valid model", exe, args(), 0, [])
    data = open(model, "rb").read()

    for frac in (0.0005, 0.1, 0.5, 0.97):
        n = int(len(data) * frac)
        p = os.path.join(bad, f"truncated_{n}.vdet")
        open(p, "wb").write(data[:n])
        check(f"model truncated to {n} bytes", exe, args(m=p), 1, [p, "corrupt model file"])
    p = os.path.join(bad, "truncated_4.vdet")
    open(p, "wb").write(data[:4])
    check("model truncated to 4 bytes", exe, args(m=p), 1, [p, "too small"])
    # The file ends in alignment padding (zeros); cut into the last object instead.
    p = os.path.join(bad, "truncated_last_object.vdet")
    open(p, "wb").write(data.rstrip(b"\0")[:-1])
    check("model cut inside its last object", exe, args(m=p), 1, [p, "corrupt model file"])

    p = os.path.join(bad, "bad_root_offset.vdet")
    open(p, "wb").write(struct.pack("<I", len(data) + 4096) + data[4:])
    check("model with a bad root offset", exe, args(m=p), 1, [p, "corrupt model file"])
    root = struct.unpack_from("<I", data, 0)[0]
    at = field_offset(data, root, 4)  # Model.schema_version
    if at is None:
        failures.append("the model stores no schema_version")
    else:
        p = os.path.join(bad, "future_version.vdet")
        open(p, "wb").write(patched(data, at, "<I", 1000))
        check("model of a future schema version", exe, args(m=p), 1, [p, "schema version 1000"])
    rig = sub_table(data, root, 10)  # Model.rig
    at = field_offset(data, rig, 24) if rig is not None else None  # Rig.hash
    if at is None:
        failures.append("the model stores no rig hash")
    else:
        p = os.path.join(bad, "rig_changed.vdet")
        open(p, "wb").write(patched(data, at, "<Q", struct.unpack_from("<Q", data, at)[0] ^ 1))
        check("model whose rig hash does not match", exe, args(m=p), 1, [p, "hash mismatch"])
    p = os.path.join(bad, "bad_vtable_offset.vdet")
    open(p, "wb").write(data[:root] + struct.pack("<i", -0x7fff0000) + data[root + 4:])
    check("model whose root table has a bad vtable offset", exe, args(m=p), 1,
          [p, "corrupt model file"])
    p = os.path.join(bad, "wrong_identifier.vdet")
    open(p, "wb").write(data[:4] + b"VDEX" + data[8:])
    check("model with another file identifier", exe, args(m=p), 1, [p, "file identifier"])

    p = os.path.join(bad, "not_a_model.vdet")
    open(p, "w").write("this is a text file, not a model\n" * 10)
    check("text file as model", exe, args(m=p), 1, [p, "not a vedet model"])
    p = os.path.join(bad, "empty.vdet")
    open(p, "wb").close()
    check("empty model file", exe, args(m=p), 1, [p, "empty"])
    check("model is a directory", exe, args(m=bad), 1, [bad, "not a regular file"])
    p = os.path.join(bad, "no_such_model.vdet")
    check("missing model file", exe, args(m=p), 1, [p, "cannot open"])

    other = os.path.join(w, "other")
    of = os.path.join(other, "features.npy")
    op = os.path.join(other, "prev_features.npy")
    check("features of another rig", exe, args(features=of), 1, [of, "shape"])
    check("past features of another rig", exe, args(prev_features=op), 1, [op, "shape"])
    f = np.load(feats)
    g = f.copy()
    g[1, 2, 0, 0] = np.nan  # an unpadded cell (padding cells are not read)
    p = os.path.join(bad, "nan.npy")
    np.save(p, g)
    check("NaN in features", exe, args(features=p), 1, [p, "non-finite"])
    g = np.load(prev)
    g[4, 0, 0, 0] = np.inf
    p = os.path.join(bad, "inf_prev.npy")
    np.save(p, g)
    check("Inf in past features", exe, args(prev_features=p), 1, [p, "non-finite"])
    p = os.path.join(bad, "no_such_features.npy")
    check("missing features file", exe, args(features=p), 1, [p])
    a2 = args()
    i = a2.index("--prev-features")
    check("2-frame model without the past frame", exe, a2[:i] + a2[i + 2:], 1,
          [model, "--prev-features"])

    if failures:
        print(f"{len(failures)} bad-input checks failed: {', '.join(failures)}")
        return 1
    print("all bad-input checks passed")
    return 0


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("make")
    m.add_argument("--vedet-convert", required=True)
    m.add_argument("--work", required=True)
    c = sub.add_parser("check")
    c.add_argument("--vedet-run", required=True)
    c.add_argument("--work", required=True)
    a = ap.parse_args()
    return make(a) if a.cmd == "make" else check_all(a)


if __name__ == "__main__":
    sys.exit(main())
