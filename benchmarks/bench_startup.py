"""Start-up, loading and topology (issue 16): whole-process times with their budgets, PASS/FAIL.

Rows
- ``jndlab --help``: whole process, median of 5 runs; budget 0.3 s.
- ``jndlab profile horse.ply -o h.npy`` (fixed front light): whole process, median of 3; budget 0.9 s.
- ``jndlab profile horse.ply`` and ``jndlab mrms``: whether the process imports numba (budget 0: the
  install's warm-up builds the ahead-of-time kernel, ``jnd/_aot.py``, which needs none).
- First run after the install's warm-up (``make install`` runs ``python -m jnd.warmup``): numba
  signatures a fresh process has to compile for a profile (fixed and light-independent, tangent
  directions), ``noise`` and ``mrms``; budget 0 (every one is loaded from numba's cache).
- The 10^6-vertex class: horse.ply subdivided twice (775,730 vertices, built here and written as a
  binary PLY), ``jndlab profile BIG.ply --light independent --lights 64``: whole-process wall and peak
  resident memory (budgets 15 s and 1 GiB); the loading + orientation + topology part is timed on
  its own in another process (load_mesh and the Profiler's set-up, no search; CPU seconds of every thread, since
  the set-up's independent pipelines run at once, jnd/_threads.py).

Every case runs in a fresh process (peak memory is that process's own).  Wall times depend on the
load of the machine (the load average is printed with them); the CPU seconds of each process (user +
system) beside them depend much less on it.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _process import measure  # benchmarks/_process.py (this folder is on sys.path)

MESHES = Path(os.environ.get("JNDLAB_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"))
BIN = Path(sys.executable).parent

FIRST_RUN = r"""
import contextlib, io, sys
from experiments.cli import main
cow, out = sys.argv[1], sys.argv[2]
runs = [["profile", cow, "-o", out + "/a.npy", "--light", "front"],
        ["profile", cow, "-o", out + "/b.ply", "--light", "independent", "--lights", "8", "--direction", "tangent"],
        ["noise", cow, "--level", "0.5", "-o", out + "/n.ply", "--samples", "2000"],
        ["mrms", cow, out + "/n.ply", "--samples", "2000"]]
for argv in runs:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(argv) == 0, argv
from jnd.warmup import cache_misses
print(sum(cache_misses().values()), cache_misses())
"""

NO_NUMBA = r"""
import contextlib, io, sys
from experiments.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    assert main(sys.argv[1:]) == 0
print(int("numba" in sys.modules))
"""

SETUP = r"""
import json, sys, time
T = time.process_time
t0 = T()
from jnd.mesh import load_mesh
from jnd.profiler import Profiler
from jnd.topology import build_topology
t1 = T()
mesh = load_mesh(sys.argv[1])
t2 = T()
build_topology(mesh)
t3 = T()
Profiler(mesh)
t4 = T()
print(json.dumps({"imports_s": t1 - t0, "load_orient_s": t2 - t1, "topology_s": t3 - t2, "profiler_setup_s": t4 - t3,
                  "reoriented": mesh.orientation.reoriented}))
"""


def _row(label: str, value: float, unit: str, budget: float, cpu_s: float | None = None) -> None:
    verdict = "PASS" if value <= budget else "FAIL"
    cpu = "" if cpu_s is None else f"  (CPU {cpu_s:.2f} s)"
    print(f"{label:62s} {value:9.3f} {unit:4s} budget <= {budget:g} {unit:4s} {verdict}{cpu}", flush=True)


def _big_mesh(folder: Path) -> Path:
    import trimesh

    from experiments.outputs import write_values
    from jnd.mesh import Mesh, load_mesh

    horse = load_mesh(MESHES / "horse.ply", orient=False)  # the file's own (inward) winding
    v, f = horse.vertices, horse.faces
    for _ in range(2):
        v, f = trimesh.remesh.subdivide(v, f)
    return write_values(folder / "horse-x16.ply", Mesh(v, f, "horse subdivided twice"), {})


def main() -> None:
    if not MESHES.is_dir():
        print(f"meshes folder {MESHES} not found (set JNDLAB_MESHES)")
        return
    jndlab = str(BIN / "jndlab")
    print(f"nproc {os.cpu_count()}, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory(prefix="bench_startup.") as tmp:
        tmp = Path(tmp)
        helps = [measure([jndlab, "--help"]) for _ in range(5)]
        _row("jndlab --help (median of 5)", statistics.median(r["wall_s"] for r in helps), "s", 0.3,
             statistics.median(r["cpu_s"] for r in helps))

        horse = MESHES / "horse.ply"
        runs = [measure([jndlab, "profile", horse, "-o", tmp / "h.npy", "--overwrite"]) for _ in range(3)]
        _row("jndlab profile horse.ply -o h.npy, fixed light (median of 3)",
             statistics.median(r["wall_s"] for r in runs), "s", 0.9, statistics.median(r["cpu_s"] for r in runs))

        for args in (["profile", horse, "-o", tmp / "n.npy", "--overwrite"],
                     ["mrms", MESHES / "bimba.off", MESHES / "bimba.off"]):
            out = subprocess.run([sys.executable, "-c", NO_NUMBA, *map(str, args)], capture_output=True, text=True,
                                 check=True)
            _row(f"numba imported by jndlab {args[0]} (0: no, the ahead-of-time kernel, jnd/_aot.py)",
                 float(out.stdout.strip().splitlines()[-1]), "", 0)

        out = subprocess.run([sys.executable, "-c", FIRST_RUN, str(MESHES / "cow.obj"), str(tmp)],
                             capture_output=True, text=True, check=True)
        n, detail = out.stdout.strip().split(" ", 1)
        _row("numba signatures compiled by a first run after the warm-up", float(n), "", 0)
        if n != "0":
            print(f"  compiled: {detail} (run `python -m jnd.warmup`, as make install does)")

        t = time.perf_counter()
        big = _big_mesh(tmp)
        print(f"(built {big.name}: horse.ply subdivided twice, in {time.perf_counter() - t:.1f} s)")
        setup = json.loads(subprocess.run([sys.executable, "-c", SETUP, str(big)], capture_output=True, text=True,
                                          check=True).stdout)
        print(f"  CPU seconds (every thread's): imports {setup['imports_s']:.2f}, loading + orientation "
              f"{setup['load_orient_s']:.2f}, topology {setup['topology_s']:.2f}, Profiler set-up (the same topology, "
              f"built once per mesh; pair normals, frequencies, frames) {setup['profiler_setup_s']:.2f} "
              f"(reoriented: {setup['reoriented']})")
        r = measure([jndlab, "profile", big, "-o", tmp / "big.npy", "--light", "independent", "--lights", "64"])
        _row("775,730 vertices, independent, 64 lights: whole process", r["wall_s"], "s", 15, r["cpu_s"])
        _row("775,730 vertices, independent, 64 lights: peak memory", r["peak_mib"], "MiB", 1024)
    print(f"(load average now {' '.join(f'{x:.2f}' for x in os.getloadavg())})")


if __name__ == "__main__":
    main()
