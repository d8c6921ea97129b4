#!/usr/bin/python3
"""Static throughput estimates of the aarch64 int8 kernels' hot loops, without a board: the
kernel translation units (runtime/src/kernels/arm/kernels.cmake) are compiled to assembly
with the cross compiler, each hot loop is cut out of it and llvm-mca runs it on the scheduling
models of three cores (and of Neoverse-N2 for i8mm, which none of the three has); the cycles
per iteration become GOPS or ns at an assumed clock.

  /usr/bin/python3 scripts/arm_mca.py --json OUT.json [--keep-asm DIR]

Compilation: aarch64-linux-gnu-g++ -S with the flags of the aarch64 build: those of
build-aarch64/compile_commands.json when that build exists (cmake
-DCMAKE_EXPORT_COMPILE_COMMANDS=ON), otherwise the ones the cmake files give (the toolchain
file's -march=armv8-a for every file, -O3 -DNDEBUG, vedet_core's and vedet_quant's include
directories). The dotprod and i8mm kernels select their instructions with target attributes
on their own bodies, so one -march serves every file, as in the build.

Loop extraction rule, per function (found by its demangled name in the .s output):
  1. A back edge is a branch (b, b.cond, cbz/cbnz, tbz/tbnz) inside the function whose target
     label is defined earlier in the function; the candidate loop is the text from that label
     to the branch, inclusive.
  2. Candidates holding a call (bl, blr) or a return are dropped: they span out-of-line blocks,
     not a loop body.
  3. Innermost: a candidate whose range holds no other candidate.
  4. Of the innermost candidates, the one with the most instances of the loop's work
     instruction (smull, sdot, smmla, smlal, tbl) is the hot loop; none is an error.
The body is every instruction of that range (labels kept, directives dropped). llvm-mca runs
it as straight-line code: forward branches inside count as instructions and every block of
the range executes each iteration, so exp_block is modelled on its full polynomial path (not
the all-zero early out) and pv_chunk on groups of keys that are not skipped.

Cycles per iteration: llvm-mca's simulated steady state, Total Cycles / iterations (1000
iterations). Its Block RThroughput, the bound from resource pressure alone, is kept in the JSON
beside it but not used: it ignores dependency chains and in-order issue, so it understates
the Cortex-A55 by 2 to 4x (dependent smull / smlal / sadalp stall its in-order issue) and the
exp loop's long dependency chain on every core. The simulation is never below it.

llvm-mca models the core's pipeline from LLVM's scheduling model only: no caches, no memory
stalls, no branch mispredictions, no front end. The figures are upper bounds of the hot loops'
throughput; the kernels' outer loops (epilogues, packing, the per-row softmax bookkeeping)
are not counted. LLVM has no Cortex-A76 model of its own: -mcpu=cortex-a76 takes its Cortex-A57
model; the model each core got is recorded (sched_model) from llvm-mca's resource names.
llvm-mca 19 is preferred (it has a Neoverse-N1 model; LLVM 14, Debian's default, models N1 as
Cortex-A57 too) and installed with apt-get when missing.
"""
import argparse
import glob
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARM = "runtime/src/kernels/arm"
CXX = "aarch64-linux-gnu-g++"
LLVM_PKG = "llvm-19"
ITERATIONS = 1000
HEAD_DIM = 32  # the released configuration's head dimension (256 channels, 8 heads)

# Assumed clocks of typical boards (none of these was measured here).
CORES = [
    {"cpu": "cortex-a76", "name": "Cortex-A76", "ghz": 2.4, "board": "RK3588's big cores",
     "features": ["dotprod"]},
    {"cpu": "neoverse-n1", "name": "Neoverse-N1", "ghz": 2.6,
     "board": "typical of N1 servers: AWS Graviton2 2.5 GHz, Ampere Altra up to 3.3 GHz",
     "features": ["dotprod"]},
    {"cpu": "cortex-a55", "name": "Cortex-A55", "ghz": 1.8, "board": "RK3588's little cores",
     "features": ["dotprod"]},
]
# None of the three has i8mm: the i8mm tile is estimated on this core's model as well, in
# cycles only (no clock assumed).
I8MM_CORE = {"cpu": "neoverse-n2", "name": "Neoverse-N2", "ghz": None, "board": None,
             "features": ["dotprod", "i8mm"]}

# The hot loops and the work one iteration does, counted from the code.
LOOPS = [
    # block_s8_neon<2>: kg += 2 (8 k values); 2 rows x 16 channels; 16 smull + 16 smlal.
    {"loop": "gemm_s8s8", "backend": "neon", "src": "gemm_neon.cc",
     "func": "block_s8_neon<2>(", "op": "smull", "macs": 2 * 16 * 8,
     "work": "2 rows x 16 channels x 8 k = 256 multiply-adds"},
    # block_dotprod<4>: kg += 4 (16 k values); 4 rows x 16 channels; 64 sdot of 16.
    {"loop": "gemm_s8s8", "backend": "dotprod", "src": "gemm_dotprod.cc",
     "func": "block_dotprod<4>(", "op": "sdot", "macs": 4 * 16 * 16,
     "work": "4 rows x 16 channels x 16 k = 1024 multiply-adds"},
    # block_i8mm<2>: kg += 2 (8 k values); 2 row pairs x 16 channels; 16 smmla of 32.
    {"loop": "gemm_s8s8", "backend": "i8mm", "src": "gemm_i8mm.cc",
     "func": "block_i8mm<2>(", "op": "smmla", "macs": 4 * 16 * 8,
     "work": "4 rows x 16 channels x 8 k = 512 multiply-adds"},
    # scores_neon: i += 8 over hd8 for 4 keys (int16 rows); 8 smlal of 4.
    {"loop": "attention_scores", "backend": "neon", "src": "attention_neon.cc",
     "func": "scores_neon(", "op": "smlal", "pairs": 4, "dims": 8,
     "work": "4 query-key pairs x 8 head-dim elements (int16)"},
    # scores_s8_dotprod: i += 16 over hd16 for 4 keys (int8 rows); 4 sdot of 16.
    {"loop": "attention_scores", "backend": "dotprod", "src": "attention_dotprod.cc",
     "func": "scores_s8_dotprod(", "op": "sdot", "pairs": 4, "dims": 16,
     "work": "4 query-key pairs x 16 head-dim elements (int8)"},
    # scores_s13_dotprod: i += 16 over hd16 for 4 keys (13-bit int16 split into bytes); 16 sdot
    # of 16 (4 per key: qh.kh, qh.kl, ql.kh, ql.kl).
    {"loop": "attention_scores", "backend": "dotprod", "src": "attention_dotprod.cc",
     "func": "scores_s13_dotprod(", "op": "sdot", "pairs": 4, "dims": 16,
     "work": "4 query-key pairs x 16 head-dim elements (13-bit int16 as bytes)"},
    # pv_chunk<4>: j += 8 keys, 4 x 8 = 32 output dims; 64 smlal by element.
    {"loop": "attention_pv", "backend": "neon", "src": "attention_neon.cc",
     "func": "pv_chunk<4>(", "op": "smlal", "pairs": 8, "dims": 32,
     "work": "8 keys x 32 head-dim elements"},
    # pv_bytes_chunk<8>: j += 16 keys, 8 x 4 = 32 output dims; 64 sdot by element (e_j split
    # into two bytes, so 2 sdot per 4 keys x 4 dims).
    {"loop": "attention_pv", "backend": "dotprod", "src": "attention_dotprod.cc",
     "func": "pv_bytes_chunk<8>(", "op": "sdot", "pairs": 16, "dims": 32,
     "work": "16 keys x 32 head-dim elements"},
    # exp_block: j += 8, one exp8 (softmax_exp of 8 scores).
    {"loop": "softmax_exp", "backend": "neon", "src": "attention_neon.cc",
     "func": "exp_block(", "op": "tbl", "keys": 8, "work": "8 keys"},
]

# The attention pair loop at HEAD_DIM: scores, exp and P.V per query-key pair, by the kernels'
# names. The dotprod (and i8mm) backend runs both attentions' scores and P.V by sdot: the
# decoder's 13-bit queries and keys (attention_s16) and int8 ones (attention_s8, --qk-bits 8).
PAIR_LOOPS = [
    {"loop": "attention_pair", "backend": "neon",
     "parts": ["scores_neon", "exp_block", "pv_chunk<4>"], "variant": "int16 q and k: attention_s16",
     "work": f"one query-key pair at head dim {HEAD_DIM}, int16 q and k: attention_s16"},
    {"loop": "attention_pair", "backend": "dotprod",
     "parts": ["scores_s13_dotprod", "exp_block", "pv_bytes_chunk<8>"],
     "variant": "int16 q and k: attention_s16", "work": f"one query-key pair at head dim {HEAD_DIM}, int16 q and k: attention_s16"},
    {"loop": "attention_pair", "backend": "dotprod",
     "parts": ["scores_s8_dotprod", "exp_block", "pv_bytes_chunk<8>"],
     "variant": "int8 q and k: attention_s8, --qk-bits 8", "work": f"one query-key pair at head dim {HEAD_DIM}, int8 q and k: attention_s8, --qk-bits 8"},
]

BRANCH = re.compile(r"^\s+(b(\.?(eq|ne|cs|hs|cc|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le|al))?|cbn?z|tbn?z)"
                    r"\s+(.+)$")
LABEL = re.compile(r"^([.\w$]+):")


def run(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw).stdout


def apt_install(pkg):
    if shutil.which("apt-get") is None or (os.geteuid() != 0 and shutil.which("sudo") is None):
        return
    sudo = [] if os.geteuid() == 0 else ["sudo"]
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    print(f"arm_mca: installing {pkg}", file=sys.stderr)
    subprocess.run(sudo + ["apt-get", "update", "-qq"], env=env, stdout=subprocess.DEVNULL)
    subprocess.run(sudo + ["apt-get", "install", "-y", "-qq", "--no-install-recommends", pkg],
                   env=env, stdout=subprocess.DEVNULL)


def find_mca():
    """The newest llvm-mca installed (llvm-mca-19 first: see the docstring)."""
    if not shutil.which("llvm-mca-19"):
        apt_install(LLVM_PKG)
    found = []
    for path in glob.glob("/usr/bin/llvm-mca-*") + glob.glob("/usr/lib/llvm-*/bin/llvm-mca"):
        m = re.search(r"llvm-mca-(\d+)$", path) or re.search(r"llvm-(\d+)/bin", path)
        found.append((int(m.group(1)), path))
    if found:
        return max(found)[1]
    if shutil.which("llvm-mca") is None:
        apt_install("llvm")
    mca = shutil.which("llvm-mca")
    if mca is None:
        sys.exit("arm_mca: no llvm-mca (Debian package llvm-19 or llvm)")
    return mca


def sources():
    text = open(os.path.join(ROOT, ARM, "kernels.cmake")).read()
    return re.findall(r"\$\{CMAKE_CURRENT_LIST_DIR\}/(\w+\.cc)", text)


def compile_flags(src):
    """The aarch64 build's flags for src, without its output options."""
    db = os.path.join(ROOT, "build-aarch64", "compile_commands.json")
    if os.path.exists(db):
        for e in json.load(open(db)):
            if os.path.basename(e["file"]) == src and ARM in e["file"]:
                args = e.get("arguments") or shlex.split(e["command"])
                out, skip = [], False
                for x in args[1:]:
                    if skip:
                        skip = False
                    elif x in ("-o", "-MT", "-MF"):
                        skip = True
                    elif x not in ("-c", "-MD", "-Werror") and not x.endswith(".cc"):
                        out.append(x)
                return out, "build-aarch64/compile_commands.json"
    init = open(os.path.join(ROOT, "targets", "aarch64-linux-gnu.cmake")).read()
    march = re.search(r'CMAKE_CXX_FLAGS_INIT "([^"]*)"', init).group(1).split()
    return (["-I" + os.path.join(ROOT, "runtime/include"), "-I" + os.path.join(ROOT, "quant/include")]
            + march + ["-O3", "-DNDEBUG", "-fPIC", "-std=c++17"]), "the cmake files"


def compile_all(tmp):
    asm = {}
    how = None
    for src in sources():
        flags, how = compile_flags(src)
        out = os.path.join(tmp, src.replace(".cc", ".s"))
        # -O3 last: whatever the build type, the estimate is of the optimised code.
        run([CXX] + flags + ["-O3", "-S", "-o", out, os.path.join(ROOT, ARM, src)])
        asm[src] = open(out).read().splitlines()
    return asm, how


def functions(lines):
    """demangled name -> (first line, last line) of each function of an assembly file."""
    spans = {}
    start = {}
    for i, line in enumerate(lines):
        m = LABEL.match(line)
        if m and m.group(1).startswith("_Z"):
            start[m.group(1)] = i
        m = re.match(r"^\s+\.size\s+(_Z[\w.$]+),\s*\.-", line)
        if m and m.group(1) in start:
            spans[m.group(1)] = (start[m.group(1)], i)
    names = list(spans)
    filt = shutil.which("aarch64-linux-gnu-c++filt") or "c++filt"
    demangled = run([filt], input="\n".join(names) + "\n").splitlines()
    return {d: spans[n] for n, d in zip(names, demangled)}


def hot_loop(lines, span, op):
    """The body of the function's innermost loop richest in `op` (the docstring's rule)."""
    a, b = span
    labels, loops = {}, []
    for i in range(a, b):
        line = lines[i]
        m = LABEL.match(line)
        if m:
            labels[m.group(1)] = i
            continue
        m = BRANCH.match(line)
        if m:
            target = m.group(4).split(",")[-1].strip()
            if target in labels:
                loops.append((labels[target], i))
    def insns(s, e):
        return [x for x in lines[s + 1:e + 1]
                if x.startswith("\t") and not x.strip().startswith((".", "//"))]
    loops = [(s, e) for s, e in loops
             if not any(x.split()[0] in ("bl", "blr", "ret") for x in insns(s, e))]
    inner = [(s, e) for s, e in loops
             if not any((s2, e2) != (s, e) and s <= s2 and e2 <= e for s2, e2 in loops)]
    def count(se):
        return sum(1 for x in insns(*se) if x.split()[0].rstrip("2") == op)
    best = max(inner, key=count, default=None)
    if best is None or count(best) == 0:
        return None
    s, e = best
    body = [x for x in lines[s:e + 1] if LABEL.match(x) or
            (x.startswith("\t") and not x.strip().startswith((".", "//")))]
    return body


def mca(binary, body, cpu, attrs, tmp):
    path = os.path.join(tmp, "loop.s")
    open(path, "w").write("\n".join(body) + "\n")
    cmd = [binary, "-mtriple=aarch64-linux-gnu", f"-mcpu={cpu}", f"-iterations={ITERATIONS}"]
    if attrs:
        cmd.append("-mattr=" + ",".join("+" + f for f in attrs))
    out = run(cmd + [path])
    def num(key):
        return float(re.search(rf"^{key}:\s+([\d.]+)", out, re.M).group(1))
    res = re.search(r"^Resources:\n\[[\d.]+\]\s+-\s+(\w+)", out, re.M)
    model = res.group(1).split("Unit")[0] if res else "?"
    return {"instructions": num("Instructions") / num("Iterations"),
            "cycles": num("Total Cycles") / num("Iterations"),
            "block_rthroughput": num("Block RThroughput"),
            "sched_model": {"A57": "Cortex-A57", "N1": "Neoverse-N1", "N2": "Neoverse-N2",
                            "CortexA55": "Cortex-A55"}.get(model, model)}


def figure(loop, r, ghz):
    """The user's figure of one iteration's cycles at ghz: GOPS, or ns per pair / key."""
    if ghz is None:
        return None
    if "macs" in loop:
        return 2 * loop["macs"] / r["cycles"] * ghz
    return r["cycles"] / per_pair(loop) / ghz


def per_pair(loop):
    """Query-key pairs at HEAD_DIM (keys for exp) that one iteration covers."""
    if "keys" in loop:
        return loop["keys"]
    return loop["pairs"] * loop["dims"] / HEAD_DIM


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", required=True, help="output file")
    ap.add_argument("--keep-asm", help="also keep the assembly and the loop bodies in this directory")
    a = ap.parse_args()
    if not shutil.which(CXX):
        apt_install("g++-aarch64-linux-gnu")
    binary = find_mca()
    mca_version = next(l.strip() for l in run([binary, "--version"]).splitlines() if "version" in l)
    cxx_version = run([CXX, "--version"]).splitlines()[0]

    with tempfile.TemporaryDirectory() as tmp:
        asm, flags_from = compile_all(tmp)
        funcs = {src: functions(lines) for src, lines in asm.items()}
        if a.keep_asm:
            os.makedirs(a.keep_asm, exist_ok=True)
            for f in glob.glob(os.path.join(tmp, "*.s")):
                shutil.copy(f, a.keep_asm)
        results = []
        for loop in LOOPS:
            name = next((n for n in funcs[loop["src"]] if loop["func"] in n), None)
            if name is None:
                sys.exit(f"arm_mca: no function {loop['func']} in {loop['src']}")
            body = hot_loop(asm[loop["src"]], funcs[loop["src"]][name], loop["op"])
            if body is None:
                sys.exit(f"arm_mca: no loop with {loop['op']} in {name}")
            if a.keep_asm:
                open(os.path.join(a.keep_asm, f"{loop['loop']}_{loop['backend']}_{loop['func'][:-1]}.s"), "w").write(
                    "\n".join(body) + "\n")
            attrs = [loop["backend"]] if loop["backend"] in ("dotprod", "i8mm") else []
            per_core = {}
            for core in CORES + [I8MM_CORE]:
                if any(f not in core["features"] for f in attrs):
                    per_core[core["cpu"]] = {"figure": None, "missing": attrs}
                    continue
                r = mca(binary, body, core["cpu"], attrs, tmp)
                r["figure"] = figure(loop, r, core["ghz"])
                r["macs_per_cycle"] = loop["macs"] / r["cycles"] if "macs" in loop else None
                per_core[core["cpu"]] = r
            entry = {k: loop[k] for k in ("loop", "backend", "work")}
            entry.update(source=f"{ARM}/{loop['src']}", function=name, kernel=loop["func"][:-1],
                         unit="GOPS" if "macs" in loop else ("ns per key" if "keys" in loop else
                                                             f"ns per query-key pair (head dim {HEAD_DIM})"),
                         iterations_per_pair=None if "macs" in loop else 1 / per_pair(loop),
                         per_core=per_core)
            if "macs" in loop:
                entry["macs_per_iteration"] = loop["macs"]
            results.append(entry)

    # The pair loop: the parts' cycles weighted by iterations per pair at HEAD_DIM.
    by_key = {r["kernel"]: r for r in results}
    for pl in PAIR_LOOPS:
        per_core = {}
        for core in CORES + [I8MM_CORE]:
            parts = [(by_key[k], by_key[k]["per_core"][core["cpu"]]) for k in pl["parts"]]
            if any(r.get("cycles") is None for _, r in parts):
                per_core[core["cpu"]] = {"figure": None}
                continue
            cyc = sum(r["cycles"] * e["iterations_per_pair"] for e, r in parts)
            ins = sum(r["instructions"] * e["iterations_per_pair"] for e, r in parts)
            per_core[core["cpu"]] = {
                "instructions": ins, "cycles": cyc,
                "figure": cyc / core["ghz"] if core["ghz"] else None,
                "sched_model": parts[0][1]["sched_model"]}
        results.append({"loop": pl["loop"], "backend": pl["backend"], "variant": pl["variant"],
                        "work": pl["work"],
                        "parts": list(pl["parts"]),
                        "unit": f"ns per query-key pair (head dim {HEAD_DIM})",
                        "note": "instructions and cycles per pair", "per_core": per_core})

    out = {"command": "scripts/arm_mca.py " + " ".join(shlex.quote(x) for x in sys.argv[1:]),
           "llvm_mca": mca_version, "llvm_mca_binary": os.path.basename(binary),
           "compiler": cxx_version, "flags_from": flags_from, "iterations": ITERATIONS,
           "head_dim": HEAD_DIM, "cores": CORES, "i8mm_core": I8MM_CORE, "loops": results}
    json.dump(out, open(a.json, "w"), indent=1)
    for r in results:
        cells = []
        for core in CORES + [I8MM_CORE]:
            c = r["per_core"][core["cpu"]]
            cells.append(f"{core['name']} " + ("-" if c.get("cycles") is None else
                         f"{c['cycles']:.1f} cyc" + (f" {c['figure']:.3g}" if c["figure"] else "")))
        print(f"{r['loop']:17} {r['backend']:8} {r.get('kernel', ''):19} " + "; ".join(cells))


if __name__ == "__main__":
    main()
