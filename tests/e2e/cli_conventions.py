#!/usr/bin/env python3
"""The command-line conventions every tool keeps: --help lists its flags and exits 0 (and every
flag it lists is one the tool accepts), --version prints the version and the git commit,
--flag=value equals --flag value, an unknown flag or a value given to a switch is one line on
stderr and exit 2.

usage: cli_conventions.py --bin DIR --work DIR
"""
import argparse
import os
import re
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
SYN = os.path.join(ROOT, "models", "synthetic", "val")
TOOLS = ["vedet-run", "vedet-convert", "vedet-drift", "vedet-eval", "vedet-nuscenes", "vedet-bench"]
failures = []


def check(cond, what):
    print(("ok   " if cond else "FAIL ") + what)
    if not cond:
        failures.append(what)


def run(cmd):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--work", required=True)
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    version = None
    for t in TOOLS:
        exe = os.path.join(a.bin, t)
        if not os.path.exists(exe):
            print(f"skip {t}: not built")
            continue
        h = run([exe, "--help"])
        check(h.returncode == 0 and "usage:" in h.stdout and "--version" in h.stdout, f"{t} --help")
        own = h.stdout.split("--benchmark_list_tests")[0] if t == "vedet-bench" else h.stdout
        # Flags of other tools the text refers to ("vedet-run --manifest") are not this tool's.
        own = re.sub(r"vedet-[a-z]+ --[a-z0-9-]+", "", own).replace("--flag", "")
        listed = sorted(set(re.findall(r"--[a-z][a-z0-9-]*", own)) - {"--help", "--version"})
        check(len(listed) >= 3, f"{t} --help lists its flags ({len(listed)})")
        for flag in listed:
            r = run([exe, flag])
            check(f"unknown flag '{flag}'" not in r.stderr and "unrecognized" not in r.stderr,
                  f"{t} accepts {flag}, which --help lists")
        v = run([exe, "--version"])
        m = re.fullmatch(re.escape(t) + r" (\d+\.\d+\.\d+) \(git ([0-9a-f]{12}(-dirty)?|unknown)\)\n", v.stdout)
        check(v.returncode == 0 and m is not None, f"{t} --version: {v.stdout.strip()!r}")
        if m:
            check(version in (None, m.group(0).split(" ", 1)[1]), f"{t}: the same version as the other tools")
            version = m.group(0).split(" ", 1)[1]
        if t != "vedet-bench":  # Google Benchmark owns the rest of vedet-bench's command line
            u = run([exe, "--no-such-flag"])
            check(u.returncode == 2 and u.stderr.count("\n") == 1 and "unknown flag '--no-such-flag'" in u.stderr,
                  f"{t} --no-such-flag: exit {u.returncode}, {u.stderr.strip()!r}")
    # --flag=value is --flag value.
    ev = os.path.join(a.bin, "vedet-eval")
    o1, o2 = os.path.join(a.work, "eval_space.json"), os.path.join(a.work, "eval_equals.json")
    r1 = run([ev, "--gt", os.path.join(SYN, "gt.json"), "--pred", os.path.join(SYN, "dets_torch.json"), "--json", o1])
    r2 = run([ev, "--gt=" + os.path.join(SYN, "gt.json"), "--pred=" + os.path.join(SYN, "dets_torch.json"), "--json=" + o2])
    check(r1.returncode == 0 and r2.returncode == 0 and open(o1).read() == open(o2).read() and r1.stdout == r2.stdout,
          "vedet-eval --flag=value equals --flag value")
    r = run([os.path.join(a.bin, "vedet-run"), "--list-backends=yes"])
    check(r.returncode == 2 and "--list-backends takes no value" in r.stderr, "a value given to a switch is refused")
    r = run([ev, "--gt=a", "--gt", "b"])
    check(r.returncode == 2 and "given twice" in r.stderr, "a flag given twice, in either form, is refused")
    if failures:
        print(f"{len(failures)} failures")
        sys.exit(1)


if __name__ == "__main__":
    main()
