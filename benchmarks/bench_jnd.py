"""JND profile speed and memory (issue: buste 256 lights <= 1.0 s, horse 64 lights <= 10 s, <= 2 GB).

Each case runs in a fresh Python process so that its peak resident memory is its own.  The numba
kernel is compiled (or loaded from its cache) before the clock starts, as it would be in any
session that computes more than one profile; the compile time is printed separately.
Reference: the authors' C++ meshJND on this machine (DESIGN.md): buste 256 lights 21.5 s at the
paper's 0.95/0.005, horse 1 fixed light 0.96 s, horse 64 lights 35.9 s.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

MESHES = Path(os.environ.get("JNDLAB_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"))

CASES = [
    # (label, mesh, light, n_lights, target seconds, meshJND seconds)
    ("buste.off, normal, independent, 256 lights", "buste.off", "independent", 256, 1.0, 21.5),
    ("horse.ply, normal, fixed front light", "horse.ply", "front", 1, None, 0.96),
    ("horse.ply, normal, independent, 64 lights", "horse.ply", "independent", 64, 10.0, 35.9),
]

CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
from jnd.mesh import load_mesh
from jnd.profiler import Profiler
import numpy as np
warm = Profiler(load_mesh(sys.argv[1]))
warm.thresholds(light=sys.argv[2], n_lights=int(sys.argv[3]), vertices=np.arange(10))
compile_s = time.perf_counter() - t0
t1 = time.perf_counter()
prof = Profiler(load_mesh(sys.argv[1]))
t2 = time.perf_counter()
res = prof.thresholds(light=sys.argv[2], n_lights=int(sys.argv[3]))
t3 = time.perf_counter()
print(json.dumps({
    "compile_s": compile_s, "setup_s": t2 - t1, "search_s": t3 - t2, "total_s": t3 - t1,
    "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    "vertices": int(res.jnd.size), "median": float(np.nanmedian(res.jnd)),
    "at_bound": res.n_at_bound, "jumps": res.n_jumps,
    "evals": float(res.evaluations.mean()), "threads": __import__("numba").get_num_threads(),
}))
"""


def main() -> None:
    if not MESHES.is_dir():
        print(f"meshes folder {MESHES} not found (set JNDLAB_MESHES)")
        return
    print(f"{'case':48s} {'wall s':>7s} {'search s':>8s} {'peak MB':>8s} {'target':>7s} {'meshJND':>8s}  median JND, evals/vertex")
    for label, mesh, light, n, target, cpp in CASES:
        out = subprocess.run([sys.executable, "-c", CHILD, str(MESHES / mesh), light, str(n)],
                             capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        ok = "" if target is None else ("ok" if r["total_s"] <= target and r["peak_mb"] <= 2048 else "MISSED")
        tgt = "-" if target is None else f"<={target:g}"
        print(f"{label:48s} {r['total_s']:7.3f} {r['search_s']:8.3f} {r['peak_mb']:8.0f} {tgt:>7s} {cpp:8.2f}  "
              f"{r['median']:.4g}, {r['evals']:.2f} {ok}")
    print(f"(wall = topology + search, after compiling; numba threads: {r['threads']}; first-call compile/cache load "
          f"{r['compile_s']:.1f} s)")


if __name__ == "__main__":
    main()
