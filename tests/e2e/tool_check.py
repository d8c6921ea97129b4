"""Shared by the bad-input tests: run a tool and check its exit status and its error line
(docs/formats.md, "Exit status": a bad file gives exit status 1 and exactly one line on stderr naming the file
and the problem; bad usage exits 2)."""
import subprocess


def check_error(failures, name, exe, args, want_rc, needles, timeout=300):
    """Runs exe args; appends name to failures unless the exit status is want_rc and the first
    stderr line holds every needle (and, for status 1, is the only line)."""
    r = subprocess.run([exe] + args, capture_output=True, text=True, timeout=timeout)
    err = r.stderr.strip()
    first = err.splitlines()[0] if err else ""
    ok = r.returncode == want_rc and all(n in first for n in needles)
    if want_rc == 1:
        ok = ok and len(err.splitlines()) == 1
    print(f"{'ok  ' if ok else 'FAIL'} {name}: exit {r.returncode}: {first}")
    if not ok:
        failures.append(name)
    return r
