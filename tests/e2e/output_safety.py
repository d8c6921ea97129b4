#!/usr/bin/env python3
"""Outputs never destroy inputs and are never half-written, for every tool.

- Every (output flag, input flag) pair of every tool, with the output given as the input's own
  path, a symbolic link to it and a hard link to it: exit status 2, one line on stderr naming
  both flags, every input file unchanged (sha256), nothing read or written.
- Two outputs naming one file: exit 2. An input inside an output directory (--dump): exit 2,
  the input unchanged.
- A write that fails for want of space (a small tmpfs when this process may mount one, and a
  file-size limit, which needs no privilege): exit 1 with one line, the previous output
  unchanged, no temporary left; the size limit's signal (SIGXFSZ) in mid-write: the same.
- vedet-convert killed (SIGTERM, SIGINT) at staggered moments of its run: the output is either
  the previous file or the complete model, and no temporary is left.

Run with /usr/bin/python3:
    output_safety.py --bin BUILD/bin --fixture BUILD/int8 --work DIR
"""
import argparse
import hashlib
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
CONFIG = os.path.join(ROOT, "models", "vedet_tiny_test.json")
RIG = os.path.join(ROOT, "models", "rigs", "nuscenes-scene0061-small.json")
SYN = os.path.join(ROOT, "models", "synthetic", "val")

failures = []


def report(ok, name, detail=""):
    print(f"{'ok  ' if ok else 'FAIL'} {name}{': ' + detail if detail else ''}")
    if not ok:
        failures.append(name)


def sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def temporaries(d):
    return sorted(n for n in os.listdir(d) if ".tmp-" in n)


def run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)


class Tool:
    """A tool's valid command line as {flag: [values]}, and which flags are inputs and outputs."""

    def __init__(self, name, exe, args, inputs, outputs, extra=()):
        self.name, self.exe, self.args = name, exe, args
        self.inputs, self.outputs, self.extra = inputs, outputs, list(extra)

    def argv(self, override=None):
        args = dict(self.args)
        args.update(override or {})
        out = [self.exe]
        for flag, values in args.items():
            if flag.startswith("--benchmark"):
                out.append(f"{flag}={values[0]}")
            else:
                out += [flag] + list(values)
        return out + self.extra


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--fixture", required=True, help="the int8 fixture directory (tiny.vdet, case/)")
    ap.add_argument("--work", required=True)
    a = ap.parse_args()
    w = os.path.abspath(a.work)
    shutil.rmtree(w, ignore_errors=True)
    inp = os.path.join(w, "in")
    os.makedirs(inp)
    case = os.path.join(a.fixture, "case")
    # Copies: nothing here may touch the fixture even if a tool misbehaves.
    files = {
        "checkpoint": ("checkpoint.pth", os.path.join(case, "checkpoint.pth")),
        "config": ("config.json", CONFIG),
        "rig": ("rig.json", RIG),
        "features": ("features.npy", os.path.join(case, "features.npy")),
        "prev": ("prev_features.npy", os.path.join(case, "prev_features.npy")),
        "motion": ("motion.json", os.path.join(case, "motion.json")),
        "model": ("model.vdet", os.path.join(a.fixture, "tiny.vdet")),
        "gt": ("gt.json", os.path.join(SYN, "gt.json")),
        "pred": ("pred.json", os.path.join(SYN, "dets_torch.json")),
    }
    p = {}
    for key, (name, src) in files.items():
        p[key] = os.path.join(inp, name)
        shutil.copyfile(src, p[key])
    # A one-frame manifest over the same files (its motion as past_cam2lidar, the rig's cameras
    # moved by the case's ego motion; identity poses).
    motion = json.load(open(p["motion"]))
    t = np.array(motion["cur_from_past"])
    past = []
    for c in json.load(open(p["rig"]))["cameras"]:
        e = c["cam2lidar"]
        m = np.array(e["matrix"]) if "matrix" in e else None
        if m is None:
            w_, x_, y_, z_ = np.array(e["rotation_wxyz"]) / np.linalg.norm(e["rotation_wxyz"])
            m = np.eye(4)
            m[:3, :3] = [[1 - 2 * (y_ * y_ + z_ * z_), 2 * (x_ * y_ - w_ * z_), 2 * (x_ * z_ + w_ * y_)],
                         [2 * (x_ * y_ + w_ * z_), 1 - 2 * (x_ * x_ + z_ * z_), 2 * (y_ * z_ - w_ * x_)],
                         [2 * (x_ * z_ - w_ * y_), 2 * (y_ * z_ + w_ * x_), 1 - 2 * (x_ * x_ + y_ * y_)]]
            m[:3, 3] = e["translation"]
        past.append({"matrix": (t @ m).tolist()})
    identity = {"rotation_wxyz": [1, 0, 0, 0], "translation": [0, 0, 0]}
    p["manifest"] = os.path.join(inp, "manifest.json")
    json.dump({"format": "vedet-manifest", "version": 1, "cameras": [f"c{i}" for i in range(len(past))],
               "frames": [{"id": "f0", "features": p["features"], "lidar2ego": identity, "ego2global": identity,
                           "past": {"features": p["prev"], "motion": {"past_cam2lidar": past, "dt": motion["dt"]}}}]},
              open(p["manifest"], "w"))
    calib = os.path.join(case, "calib")
    for i in range(2):
        for stem, ext in (("features", "npy"), ("prev_features", "npy"), ("motion", "json")):
            dst = os.path.join(inp, f"calib_{stem}_{i}.{ext}")
            shutil.copyfile(os.path.join(calib, f"{stem}_{i}.{ext}"), dst)
    cams = []
    for i in range(6):  # never read: the refusal comes first
        cams.append(os.path.join(inp, f"cam{i}.png"))
        open(cams[-1], "wb").write(b"\x89PNG not really")
    out = os.path.join(w, "out")
    os.makedirs(out)
    calib_f = [os.path.join(inp, f"calib_features_{i}.npy") for i in range(2)]
    calib_p = [os.path.join(inp, f"calib_prev_features_{i}.npy") for i in range(2)]
    calib_m = [os.path.join(inp, f"calib_motion_{i}.json") for i in range(2)]
    b = lambda n: os.path.join(a.bin, n)  # noqa: E731
    common_frame = {"--features": [p["features"]], "--prev-features": [p["prev"]],
                    "--motion": [p["motion"]]}
    tools = [
        Tool("vedet-run (float)", b("vedet-run"),
             {"--checkpoint": [p["checkpoint"]], "--config": [p["config"]], "--rig": [p["rig"]],
              **common_frame, "--out": [os.path.join(out, "dets.json")],
              "--bev": [os.path.join(out, "bev.png")], "--gt": [p["gt"]],
              "--picture": [os.path.join(out, "cams.png")], "--camera-images": cams},
             ["--checkpoint", "--config", "--rig", "--features", "--prev-features", "--motion",
              "--gt", "--camera-images"], ["--out", "--bev", "--picture"]),
        Tool("vedet-run (int8)", b("vedet-run"),
             {"--model": [p["model"]], **common_frame, "--out": [os.path.join(out, "dets.json")],
              "--bev": [os.path.join(out, "bev.png")]},
             ["--model", "--features", "--prev-features", "--motion"], ["--out", "--bev"]),
        Tool("vedet-convert", b("vedet-convert"),
             {"--checkpoint": [p["checkpoint"]], "--config": [p["config"]], "--rig": [p["rig"]],
              "--calib": calib_f, "--calib-prev": calib_p, "--calib-motion": calib_m,
              "--out": [os.path.join(out, "model.vdet")]},
             ["--checkpoint", "--config", "--rig", "--calib", "--calib-prev", "--calib-motion"],
             ["--out"], ["--quiet"]),
        Tool("vedet-drift", b("vedet-drift"),
             {"--model": [p["model"]], "--checkpoint": [p["checkpoint"]], "--config": [p["config"]],
              "--rig": [p["rig"]], **common_frame, "--json": [os.path.join(out, "drift.json")]},
             ["--model", "--checkpoint", "--config", "--rig", "--features", "--prev-features",
              "--motion"], ["--json"]),
        Tool("vedet-eval", b("vedet-eval"),
             {"--pred": [p["pred"]], "--gt": [p["gt"]], "--manifest": [p["manifest"]],
              "--json": [os.path.join(out, "eval.json")]},
             ["--pred", "--gt", "--manifest"], ["--json"]),
    ]
    tools.append(Tool("vedet-run (manifest)", b("vedet-run"),
                      {"--model": [p["model"]], "--manifest": [p["manifest"]],
                       "--out": [os.path.join(out, "frames.json")],
                       "--nuscenes-out": [os.path.join(out, "submission.json")]},
                      ["--model", "--manifest"], ["--out", "--nuscenes-out"]))
    if os.path.exists(b("vedet-bench")):
        tools.append(Tool("vedet-bench", b("vedet-bench"),
                          {"--config": [p["config"]], "--rig": [p["rig"]], "--model": [p["model"]],
                           "--benchmark_out": [os.path.join(out, "bench.json")]},
                          ["--config", "--rig", "--model"], ["--benchmark_out"],
                          ["--benchmark_filter=NONE"]))
    all_inputs = [os.path.join(inp, n) for n in sorted(os.listdir(inp))]
    before = {f: sha(f) for f in all_inputs}

    def inputs_unchanged(name):
        changed = [f for f in all_inputs if sha(f) != before[f]]
        if changed:
            report(False, f"{name}: inputs changed", ", ".join(changed))
            for f in changed:  # restore for the cases that follow
                key = [k for k, (n, _) in files.items() if os.path.join(inp, n) == f]
                if key:
                    shutil.copyfile(files[key[0]][1], f)
            return False
        return True

    def expect_refusal(name, cmd, needles):
        r = run(cmd)
        lines = r.stderr.strip().splitlines()
        ok = r.returncode == 2 and len(lines) == 1 and all(n in lines[0] for n in needles)
        ok = inputs_unchanged(name) and ok
        report(ok, name, f"exit {r.returncode}: {lines[0] if lines else ''}")

    # The valid commands work (the refusals below are not about something else).
    for t in tools:
        cmd = t.argv()
        if t.name == "vedet-run (float)":  # no pictures in the valid run: the PNGs are fake
            cmd = Tool(t.name, t.exe, {k: v for k, v in t.args.items()
                                       if k not in ("--picture", "--camera-images", "--gt")},
                       [], []).argv()
        r = run(cmd)
        report(r.returncode == 0, f"{t.name}: the valid command", f"exit {r.returncode} {r.stderr.strip()[:200]}")
    inputs_unchanged("valid commands")

    # Every output flag onto every input flag: the path itself, a symbolic and a hard link.
    pairs = 0
    for t in tools:
        for o in t.outputs:
            for i in t.inputs:
                target = t.args[i][0]
                soft = os.path.join(out, "soft_link")
                hard = os.path.join(out, "hard_link")
                for path in (soft, hard):
                    if os.path.lexists(path):
                        os.remove(path)
                os.symlink(target, soft)
                os.link(target, hard)
                for how, path in (("path", target), ("symlink", soft), ("hard link", hard)):
                    expect_refusal(f"{t.name} {o} onto {i} ({how})", t.argv({o: [path]}),
                                   [o, i, "same file"])
                    pairs += 1
    report(pairs >= 100, f"{pairs} same-file cases")

    # The three commands of the issue, literally.
    expect_refusal("vedet-convert --out my.pth (the checkpoint)",
                   tools[2].argv({"--out": [p["checkpoint"]]}), ["--out", "--checkpoint"])
    expect_refusal("vedet-run --model --out f.npy (the features)",
                   [b("vedet-run"), "--model", p["model"], "--features", p["features"],
                    "--prev-features", p["prev"], "--motion", p["motion"], "--out", p["features"]],
                   ["--out", "--features"])
    expect_refusal("vedet-run --model --out m.vdet (the model)",
                   [b("vedet-run"), "--model", p["model"], "--features", p["features"],
                    "--prev-features", p["prev"], "--motion", p["motion"], "--out", p["model"]],
                   ["--out", "--model"])

    # Two outputs naming one file.
    same = os.path.join(out, "same.png")
    expect_refusal("vedet-run --out and --bev the same file",
                   tools[1].argv({"--out": [same], "--bev": [same]}), ["--out", "--bev", "same file"])

    # An input inside a --dump directory, under a name the dump writes.
    dump = os.path.join(w, "dumpdir")
    os.makedirs(dump)
    shutil.copyfile(p["features"], os.path.join(dump, "layer_out.npy"))
    h = sha(os.path.join(dump, "layer_out.npy"))
    r = run([b("vedet-run"), "--model", p["model"], "--features", os.path.join(dump, "layer_out.npy"),
             "--prev-features", p["prev"], "--motion", p["motion"], "--out",
             os.path.join(out, "dets.json"), "--dump", dump])
    lines = r.stderr.strip().splitlines()
    report(r.returncode == 2 and len(lines) == 1 and "--dump" in lines[0] and "--features" in lines[0]
           and "same file" in lines[0] and sha(os.path.join(dump, "layer_out.npy")) == h
           and not temporaries(dump) and not os.path.exists(os.path.join(dump, "key_pos.npy")),
           "--dump into the directory of an input, refused before anything is written",
           f"exit {r.returncode}: {lines[0] if lines else ''}")
    # A file of --report named by --json too.
    rep = os.path.join(w, "report")
    expect_refusal("vedet-drift --json inside --report as report.md",
                   tools[3].argv({"--json": [os.path.join(rep, "report.md")], "--report": [rep]}),
                   ["--json", "--report", "same file"])
    # The same device twice is fine.
    r = run(tools[1].argv({"--out": ["/dev/null"], "--bev": ["/dev/null"]}))
    report(r.returncode == 0, "vedet-run --out /dev/null --bev /dev/null", f"exit {r.returncode}")

    convert = tools[2]
    model_out = os.path.join(out, "model.vdet")
    complete = open(model_out, "rb").read()  # the valid conversion's output
    previous = b"the previous model file, which must survive\n"

    def check_previous_kept(name, r, want_rc, d, needle=""):
        lines = r.stderr.strip().splitlines()
        rc_ok = r.returncode == want_rc
        one_line = want_rc != 1 or (len(lines) == 1 and needle in lines[0])
        kept = open(os.path.join(d, "model.vdet"), "rb").read() == previous
        left = temporaries(d)
        report(rc_ok and one_line and kept and not left, name,
               f"exit {r.returncode}, previous kept {kept}, temporaries {left}: "
               f"{lines[0] if lines else ''}")

    # A file-size limit (no privilege needed): EFBIG with SIGXFSZ ignored, the signal without.
    def limited(ignore):
        def f():
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN if ignore else signal.SIG_DFL)
            resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))
        return f
    open(model_out, "wb").write(previous)
    r = run(convert.argv(), preexec_fn=limited(True))
    check_previous_kept("vedet-convert with a 4 KiB file-size limit (EFBIG)", r, 1, out, "write failed")
    r = run(convert.argv(), preexec_fn=limited(False))
    check_previous_kept("vedet-convert killed by SIGXFSZ in mid-write", r, -signal.SIGXFSZ, out)

    # A full filesystem: a 64 KiB tmpfs (needs the right to mount; skipped otherwise).
    mnt = os.path.join(w, "tmpfs")
    os.makedirs(mnt)
    m = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", mnt], capture_output=True, text=True)
    if m.returncode != 0:
        print(f"skip full tmpfs: cannot mount here ({m.stderr.strip()}); the size limit above covers the same path")
    else:
        try:
            open(os.path.join(mnt, "model.vdet"), "wb").write(previous)
            with open(os.path.join(mnt, "filler"), "wb") as f:  # leave less than the model needs
                f.write(b"\0" * (64 * 1024 - 8192))
            r = run(convert.argv({"--out": [os.path.join(mnt, "model.vdet")]}))
            os.remove(os.path.join(mnt, "filler"))
            check_previous_kept("vedet-convert onto a full tmpfs", r, 1, mnt, "No space left")
        finally:
            subprocess.run(["umount", mnt])
    r = run(tools[1].argv({"--out": ["/dev/full"]}))
    lines = r.stderr.strip().splitlines()
    report(r.returncode == 1 and len(lines) == 1 and "/dev/full: write failed" in lines[0],
           "vedet-run --out /dev/full", f"exit {r.returncode}: {lines[0] if lines else ''}")

    # Killed half-way: staggered SIGTERM / SIGINT over the conversion's run time.
    t0 = time.monotonic()
    run(convert.argv())
    duration = time.monotonic() - t0
    killed = 0
    for k in range(10):
        open(model_out, "wb").write(previous)
        proc = subprocess.Popen(convert.argv(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(duration * (k + 0.5) / 10)
        sig = signal.SIGTERM if k % 2 == 0 else signal.SIGINT
        proc.send_signal(sig)
        rc = proc.wait()
        killed += rc == -sig
        now = open(model_out, "rb").read()
        left = temporaries(out)
        report((now == previous or now == complete) and not left and rc in (0, -sig),
               f"vedet-convert sent {signal.Signals(sig).name} at {(k + 0.5) / 10:.0%} of its run",
               f"exit {rc}, output {'previous' if now == previous else 'complete' if now == complete else 'DAMAGED'}, "
               f"temporaries {left}")
    report(killed >= 5, f"{killed} of 10 conversions ended by the signal")
    inputs_unchanged("at the end")

    if failures:
        print(f"{len(failures)} failures: {failures}")
        sys.exit(1)
    print("outputs never replaced an input and were never half-written")


if __name__ == "__main__":
    main()
