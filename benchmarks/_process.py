"""One whole ``jndlab`` (or any) process measured from outside: wall time, CPU time and the peak resident
memory of that child alone (shared by bench_jnd.py and bench_startup.py; not a benchmark itself)."""

from __future__ import annotations

import json
import subprocess
import sys

# Runs a command in a child of a fresh interpreter, so that RUSAGE_CHILDREN is that command's alone.
MEASURE = r"""
import json, resource, subprocess, sys, time
t = time.perf_counter()
r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
wall = time.perf_counter() - t
u = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"rc": r.returncode, "wall_s": wall, "cpu_s": u.ru_utime + u.ru_stime, "err": r.stderr.decode()[-400:],
                  "peak_mib": u.ru_maxrss / 1024}))
"""


def measure(cmd: list) -> dict:
    """``{"wall_s", "cpu_s", "peak_mib", ...}`` of running ``cmd``; raises with its stderr if it fails."""
    out = subprocess.run([sys.executable, "-c", MEASURE, *map(str, cmd)], capture_output=True, text=True, check=True)
    r = json.loads(out.stdout)
    if r["rc"] != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed: {r['err']}")
    return r


#: Source of ``peak_mib()`` for a benchmark's child script (``python -c``): the child's own peak
#: resident memory, VmHWM of /proc/self/status, which exec resets.  ``ru_maxrss`` of RUSAGE_SELF is
#: not the child's own: Linux carries across exec the high-water mark of the memory the child was
#: forked with, so every child of benchmarks/run.py reported at least run.py's own size (829 MiB for
#: each simplification case after the other benchmarks had run).  (``measure`` is not affected: its
#: command is forked from a fresh, small interpreter.)
PEAK_MIB_SOURCE = """
def peak_mib():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
"""

