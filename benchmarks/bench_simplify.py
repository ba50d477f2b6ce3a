"""JND-driven simplification at the paper's scale (issue 14 item 5): speed, peak memory and reduction.

Budgets (2-core machine, light-independent JNDs with the default 64 lights, to the JND stop):

- ``buste.off`` subdivided once (32,634 vertices; its midpoints are invisible to remove): <= 10 s;
- a 250,000-vertex mesh built here: ``horse.ply`` subdivided once (193,934 vertices), its longest
  edges split until 250,000 vertices, every vertex moved along its normal by up to 1 % of its mean
  edge length (uniform, seed 1): <= 60 s and <= 2 GiB peak memory.

Each case runs in a fresh Python process so that its peak resident memory is its own; the mesh is
built and the compiled code loaded (a small simplification first) before the clock starts.  The
wall-clock time is measured on whatever else the machine is running: the load average is printed
beside it, and so is the process's CPU time (all threads; numba's OpenMP threads spin for a while
after each parallel call, so with ``NUMBA_NUM_THREADS=1`` it is the work itself).  The budgeted cases
run several times in their process (3 and 2; the result is the same mesh every time) and the fastest
run is compared with the budget, every run printed: this machine's speed drifts by up to 1.5x within
minutes, and other work only ever slows a run down.  Also printed, without budgets: ``bimba.off`` and ``horse.ply`` to their JND stops, with
Eq. (19)'s score against the original and that of MeshLab's quadric collapse at the same size.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from _process import PEAK_MIB_SOURCE  # benchmarks/_process.py (this folder is on sys.path)

MESHES = Path(os.environ.get("JNDLAB_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"))
MIB_BUDGET = 2048

CASES = [
    # (label, builder, budget seconds, runs)
    ("buste.off subdivided once", "buste_subdivided", 10.0, 3),
    ("horse.ply subdivided, split to 250k, perturbed 1 %", "horse_250k", 60.0, 2),
    ("bimba.off", "bimba", None, 1),
    ("horse.ply", "horse", None, 1),
]

CHILD = PEAK_MIB_SOURCE + r"""
import json, os, resource, sys, time
import numpy as np
from jnd.mesh import Mesh, load_mesh
from jnd.simplification import manifold_report, simplify
from jnd.simplification.dense import midpoint_subdivision, perturb_along_normals, split_longest_edges

meshes, builder, runs = sys.argv[1], sys.argv[2], int(sys.argv[3])
n_original = None
if builder == "buste_subdivided":
    original = load_mesh(os.path.join(meshes, "buste.off"))
    mesh, n_original = midpoint_subdivision(original), original.n_vertices
elif builder == "horse_250k":
    mesh = split_longest_edges(midpoint_subdivision(load_mesh(os.path.join(meshes, "horse.ply"))), 250_000)
    mesh = perturb_along_normals(mesh, 0.01, np.random.default_rng(1))
else:
    mesh = load_mesh(os.path.join(meshes, builder + (".off" if builder == "bimba" else ".ply")))
# load the compiled code (numba cache) before the clock starts
xs = np.linspace(0, 1, 9)
x, y = np.meshgrid(xs, xs, indexing="ij")
idx = np.arange(81).reshape(9, 9)
a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
simplify(Mesh(np.stack([x.ravel(), y.ravel(), 0.01 * np.sin(7 * x.ravel())], 1),
              np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])))
cpu = lambda: sum(resource.getrusage(resource.RUSAGE_SELF)[:2])  # noqa: E731
timed = []
for _ in range(runs):
    r = None  # the last run's result released first: the peak is that of one run
    t, c = time.perf_counter(), cpu()
    r = simplify(mesh)
    timed.append((time.perf_counter() - t, cpu() - c, r.vertices_after))
assert len({v for _, _, v in timed}) == 1, timed  # deterministic: every run the same mesh
seconds, cpu_s, _ = min(timed)
out = {"vertices_before": r.vertices_before, "vertices_after": r.vertices_after, "seconds": seconds, "cpu_s": cpu_s,
       "runs_s": [w for w, _, _ in timed],
       "peak_mib": peak_mib(), "reduction": r.reduction,
       "stopped": r.stopped, "jnd_queries": r.jnd_queries, "jnd_proofs": r.jnd_proofs, "collapses": r.collapses,
       "valid_manifold": manifold_report(r.mesh)["valid_manifold"],
       "threads": __import__("numba").get_num_threads(), "load": os.getloadavg()[0]}
if n_original is not None:
    out["midpoints_left"] = int(np.sum(r.vertex_ids >= n_original))
if builder in ("bimba", "horse"):
    from jnd.profiler import Profiler
    from jnd.simplification import simplification_score
    from experiments.simplification_compare import quadric_baseline
    prof = Profiler(mesh)
    out["score_jnd"] = simplification_score(prof, r.mesh).score
    out["score_quadric"] = simplification_score(prof, quadric_baseline(mesh, r.vertices_after)).score
print(json.dumps(out))
"""


def main() -> None:
    if not MESHES.is_dir():
        print(f"meshes folder {MESHES} not found (set JNDLAB_MESHES)")
        return
    print(f"{'case':52s} {'vertices':>19s} {'seconds':>8s} {'peak MiB':>8s} {'fewer':>6s}  budget")
    for label, builder, budget, runs in CASES:
        proc = subprocess.run([sys.executable, "-c", CHILD, str(MESHES), builder, str(runs)], capture_output=True,
                              text=True)
        if proc.returncode != 0:
            print(f"{label:52s} FAILED: {proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode}")
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        verts = f"{r['vertices_before']:,} -> {r['vertices_after']:,}"
        if budget is None:
            verdict = "-"
        else:
            ok = r["seconds"] <= budget and r["peak_mib"] <= MIB_BUDGET
            verdict = f"<= {budget:g} s, <= {MIB_BUDGET} MiB: {'PASS' if ok else 'FAIL'}"
        print(f"{label:52s} {verts:>19s} {r['seconds']:8.1f} {r['peak_mib']:8.0f} {100 * r['reduction']:5.1f}%  "
              f"{verdict}  [load {r['load']:.1f}]", flush=True)
        extra = [f"runs {' '.join(f'{x:.1f}' for x in r['runs_s'])} s (the fastest above)", f"CPU {r['cpu_s']:.1f} s", f"stopped: {r['stopped']}", f"{r['collapses']:,} collapses", f"{r['jnd_queries']:,} edge JNDs searched",
                 f"{r['jnd_proofs']:,} half-edges proved visible by one evaluation",
                 f"valid manifold: {r['valid_manifold']}"]
        if "midpoints_left" in r:
            extra.append(f"midpoints left: {r['midpoints_left']}")
        if "score_jnd" in r:
            extra.append(f"S (Eq. 19) JND {r['score_jnd']:.4f}, quadric at the same size {r['score_quadric']:.4f}")
        print(f"    {'; '.join(extra)}")
    print(f"(numba threads: {r['threads']}; wall-clock after loading the compiled code; "
          f"peak MiB = the case's own process, mesh building included)")


if __name__ == "__main__":
    main()
