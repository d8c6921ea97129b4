#!/usr/bin/env python3
"""The per-instruction-set translation units keep everything but their entry points internal.

    isa_linkage.py --nm NM LIB.a [LIB.a ...]

Each SIMD kernel unit (gemm_avx2.cc, attention_avx512vnni.cc, gemm_dotprod.cc, ...) is compiled
with its own -m / -march flags. An inline function or template it instantiates with external
linkage becomes a weak (COMDAT) symbol, and the linker keeps one copy of it for the whole
program: possibly the AVX-512 build of it, which the AVX2 path then calls on a CPU without
AVX-512 (an illegal instruction, on some machines only). So in every such unit:
  * no weak or unique global symbol (nm types W, V, u);
  * on x86 every global symbol it defines names its own instruction set (f_avx2, ...);
  * on ARM the dotprod and i8mm units likewise; the NEON units may share helpers, because
    NEON is the aarch64 baseline that every other unit may also use.
Exit 1 naming the unit and the symbol."""
import argparse
import re
import subprocess
import sys

ISAS = ["avx512vnni", "avxvnni", "avx2", "dotprod", "i8mm", "neon"]
MAY_SHARE = {"neon"}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--nm", required=True)
    p.add_argument("libs", nargs="+")
    a = p.parse_args()
    units = 0
    bad = []
    for lib in a.libs:
        out = subprocess.run([a.nm, "-A", "-C", "--defined-only", lib], check=True,
                             capture_output=True, text=True).stdout
        seen = set()
        for line in out.splitlines():
            m = re.match(r"^[^:]+:([^:]+\.o):\s*(?:[0-9a-fA-F]+\s+)?([A-Za-z])\s+(.*)$", line)
            if not m:
                continue
            member, kind, name = m.groups()
            isa = next((i for i in ISAS if re.search(rf"_{i}\.c[a-z]*\.o$", member)), None)
            if isa is None:
                continue
            seen.add(member)
            if kind in "WVu":
                bad.append(f"{lib}: {member}: weak/unique symbol ({kind}) {name}")
            elif kind.isupper() and isa not in MAY_SHARE and f"_{isa}" not in name.split("(")[0]:
                bad.append(f"{lib}: {member}: global symbol not named for {isa}: {name}")
        units += len(seen)
    if units == 0:
        print("isa_linkage: no instruction-set units found in " + " ".join(a.libs), file=sys.stderr)
        return 1
    for b in bad:
        print("isa_linkage: " + b, file=sys.stderr)
    if bad:
        return 1
    print(f"isa_linkage: {units} instruction-set units, only their own entry points are global")
    return 0


if __name__ == "__main__":
    sys.exit(main())
