"""JND profile speed and memory, with issue 16's budgets and PASS/FAIL.

Rows
- buste.off, 256 lights, light-independent: search seconds (``Profiler.thresholds``, the fastest of
  :data:`REPEATS` in one process, every run printed); budget 0.7 s.
- horse.ply, fixed front light: search seconds (no budget; meshJND's whole run beside it).
- horse.ply, 64 lights, light-independent: search seconds; budget 1.2 s.
- horse.ply, 64 lights, light-independent, whole process ``jndlab profile horse.ply --light
  independent --lights 64 -o h.npy``: peak resident memory of that process; budget 180 MiB.
- 400 small queries (8 vertices of horse.ply, 64 lights, one kernel call each), alone and in two
  processes at once, with jndlab's OpenMP spin count and with libgomp's default (no budget: how
  much two jndlab processes slow each other, ``jnd/_numba.py``; with the ahead-of-time kernel,
  ``jnd/_aot.py``, the spin count does not apply: no OpenMP thread is started).

Each case runs in a fresh Python process so that its peak resident memory is its own.  The numba
kernel is compiled (or loaded from its cache) on a few vertices before the clock starts, as it would
be in any session that computes more than one profile; that first call is printed separately, and
its profiler is released before the measured one is built.  Seconds are wall-clock with the
process's CPU seconds (user + system, its forked workers' included) beside them; the load average is printed with them.
Reference: the authors' C++ meshJND on this machine (DESIGN.md): buste 256 lights 21.5 s at the
paper's 0.95/0.005, horse 1 fixed light 0.96 s, horse 64 lights 35.9 s.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _process import PEAK_MIB_SOURCE, measure  # benchmarks/_process.py (this folder is on sys.path)

MESHES = Path(os.environ.get("JNDLAB_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"))
BIN = Path(sys.executable).parent

CASES = [
    # (label, mesh, light, n_lights, budget for the search in seconds or None, meshJND seconds)
    ("buste.off, normal, independent, 256 lights", "buste.off", "independent", 256, 0.7, 21.5),
    ("horse.ply, normal, fixed front light", "horse.ply", "front", 1, None, 0.96),
    ("horse.ply, normal, independent, 64 lights", "horse.ply", "independent", 64, 1.2, 35.9),
]
#: Searches timed per case (the same profiler, one after the other): the best is compared with the budget and every
#: run is printed.  (This 2-core machine's speed drifts: the same search of horse.ply at 64 lights took 0.97-1.48 s
#: in six fresh processes within ten minutes, idle machine.  Other work only ever slows a run down, so the
#: fastest of a few is what the code costs, as ``timeit`` reports it.)
REPEATS = 3
#: Peak resident memory of the whole ``jndlab profile`` process, horse.ply, 64 lights (issue 16).
PEAK_BUDGET_MIB = 180

CHILD = PEAK_MIB_SOURCE + r"""
import gc, json, os, resource, sys, time
W = time.perf_counter
C = lambda: sum(os.times()[:4])  # this process's CPU seconds and its forked workers' (jnd._forked)
t0 = W()
from jnd.mesh import load_mesh
from jnd.profiler import Profiler
import numpy as np
warm = Profiler(load_mesh(sys.argv[1]))
warm.thresholds(light=sys.argv[2], n_lights=int(sys.argv[3]), vertices=np.arange(10))
del warm
gc.collect()
compile_s = W() - t0
t1, c1 = W(), C()
prof = Profiler(load_mesh(sys.argv[1]))
t2, c2 = W(), C()
runs = []
for _ in range(int(sys.argv[4])):
    t3, c3 = W(), C()
    res = prof.thresholds(light=sys.argv[2], n_lights=int(sys.argv[3]))
    runs.append((W() - t3, C() - c3))
best = min(runs)
print(json.dumps({
    "compile_s": compile_s, "setup_s": t2 - t1, "search_s": best[0], "search_cpu_s": best[1],
    "search_runs_s": [w for w, _ in runs],
    "peak_mib": peak_mib(),
    "vertices": int(res.jnd.size), "median": float(np.nanmedian(res.jnd)),
    "at_bound": res.n_at_bound, "jumps": res.n_jumps,
    "evals": float(res.evaluations.mean()), "threads": __import__("jnd._forked", fromlist=["_"]).worker_count(),
    "aot": __import__("jnd._aot", fromlist=["_"]).load() is not None, "numba": "numba" in sys.modules,
}))
"""

#: Parallel kernel calls of a few vertices each, as the simplification and the simulated observers make them.
SMALL_CALLS = 400
SMALL_CHILD = r"""
import sys, time
import numpy as np
from jnd.profiler import Profiler
prof = Profiler(sys.argv[1])
prof.thresholds(light="independent", n_lights=64, vertices=np.arange(4))
t = time.perf_counter()
for i in range(int(sys.argv[2])):
    prof.thresholds(light="independent", n_lights=64, vertices=np.arange(8 * i, 8 * i + 8))
print(time.perf_counter() - t)
"""


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _verdict(value: float, budget: float) -> str:
    return "PASS" if value <= budget else "FAIL"


def _small_calls(mesh: Path, spin: str | None, processes: int) -> list[float]:
    """Seconds of SMALL_CHILD in ``processes`` processes started together, at this GOMP_SPINCOUNT (None: jndlab's)."""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    if spin is not None:
        env["GOMP_SPINCOUNT"] = spin
    procs = [subprocess.Popen([sys.executable, "-c", SMALL_CHILD, str(mesh), str(SMALL_CALLS)], stdout=subprocess.PIPE,
                              text=True, env=env) for _ in range(processes)]
    return [float(p.communicate()[0].strip().splitlines()[-1]) for p in procs]


def main() -> None:
    if not MESHES.is_dir():
        print(f"meshes folder {MESHES} not found (set JNDLAB_MESHES)")
        return
    print(f"nproc {os.cpu_count()}, load average {_load()}")
    print(f"{'case':46s} {'search s':>8s} {'(CPU s)':>8s} {'set-up s':>8s} {'peak MiB':>8s} {'budget':>9s} {'':4s} "
          f"{'meshJND':>7s}  median JND, evals/vertex; every run (s)")
    r = {}
    for label, mesh, light, n, budget, cpp in CASES:
        out = subprocess.run([sys.executable, "-c", CHILD, str(MESHES / mesh), light, str(n), str(REPEATS)],
                             capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        tgt = "-" if budget is None else f"<= {budget:g} s"
        verdict = "" if budget is None else _verdict(r["search_s"], budget)
        print(f"{label:46s} {r['search_s']:8.3f} {r['search_cpu_s']:8.3f} {r['setup_s']:8.3f} {r['peak_mib']:8.0f} "
              f"{tgt:>9s} {verdict:4s} {cpp:7.2f}  {r['median']:.4g}, {r['evals']:.2f}; "
              f"{' '.join(f'{x:.3f}' for x in r['search_runs_s'])}", flush=True)
    print(f"(search = the fastest of {REPEATS} Profiler.thresholds after the first call (CPU seconds of that run); "
          f"set-up = load_mesh + Profiler; workers (forked processes or numba threads): {r['threads']}; kernel: "
          f"{'ahead-of-time (jnd._aot), numba not imported' if r['aot'] and not r['numba'] else 'numba'}; "
          f"first call (imports, cache load) {r['compile_s']:.1f} s)")
    for label, spin in (("jndlab's", None), ("libgomp's default", "300000")):
        alone = _small_calls(MESHES / "horse.ply", spin, 1)[0]
        both = _small_calls(MESHES / "horse.ply", spin, 2)
        print(f"{SMALL_CALLS} small queries (horse.ply, 64 lights), {label} OpenMP spin count: alone {alone:.2f} s, "
              f"two processes at once {both[0]:.2f} s and {both[1]:.2f} s", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench_jnd.") as tmp:
        cmd = [str(BIN / "jndlab"), "profile", str(MESHES / "horse.ply"), "--light", "independent", "--lights", "64",
               "-o", str(Path(tmp) / "h.npy")]
        m = measure(cmd)
    # the floor under any mesh: Python, numpy and the profiler imported (the ahead-of-time kernel: no numba)
    floor = measure([sys.executable, "-c", "import jnd.profiler"])
    print(f"{'jndlab profile horse.ply --light independent --lights 64: peak memory':72s} {m['peak_mib']:7.1f} MiB "
          f"budget <= {PEAK_BUDGET_MIB} MiB {_verdict(m['peak_mib'], PEAK_BUDGET_MIB)}  (whole process {m['wall_s']:.2f} s, "
          f"CPU {m['cpu_s']:.2f} s; meshJND 95 MiB)")
    print(f"    of which the floor before any mesh (python -c 'import jnd.profiler': numpy imported): "
          f"{floor['peak_mib']:.1f} MiB")
    print(f"(load average now {_load()})")


if __name__ == "__main__":
    main()
