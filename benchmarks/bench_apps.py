"""Benchmarks and acceptance figures of the JND applications (issues 7, 12, 16): noise, MRMS and its
matching, closest points against libigl and point-cloud-utils, Draco quantization, the validation
stimuli and the quantization sweep (the simplification rows are in bench_simplify.py).

Run with ``.venv/bin/python benchmarks/run.py apps``.  Wall-clock times on whatever else the machine
is running (2 cores); the load average is printed so that a slow figure can be judged.  Budgets:
noise on horse.ply <= 15 s, quantization sweep 6-16 bits on horse.ply <= 60 s; issue 16: ``jndlab mrms``
of two 10k-vertex meshes <= 1 s whole process whatever their distance, ``jndlab noise --match-mrms`` on
bimba.off <= 5 s whole process with any light.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

MESHES = Path(os.environ.get("JNDLAB_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"))


def _load():
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _timed(label: str, budget: float | None, fn):
    start = time.perf_counter()
    out = fn()
    dt = time.perf_counter() - start
    verdict = "" if budget is None else (f"  (budget {budget:g} s: {'PASS' if dt <= budget else 'FAIL'})")
    print(f"  {label}: {dt:.2f} s{verdict}  [load average {_load():.2f}]", flush=True)
    return out, dt


def _jndlab(*args) -> float:
    """Wall time of one whole ``jndlab`` process (start-up, imports and loading included); raises on failure."""
    import subprocess
    import sys

    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "experiments.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[1])
    dt = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"jndlab {' '.join(map(str, args))}: {proc.stderr.strip()}")
    return dt


def _row(label: str, seconds: float, budget: float) -> None:
    print(f"  {label}: {seconds:.2f} s  (budget {budget:g} s: {'PASS' if seconds <= budget else 'FAIL'})"
          f"  [load average {_load():.2f}]", flush=True)


def _noisy_copies(mesh, tmp: Path) -> dict:
    """bimba + JND noise of level 1 under the default light-independent mode (near: about 0.02 % of the
    diagonal) and under the front light (far: back-facing vertices get the search bound, about 10 %)."""
    from experiments.outputs import write_values
    from jnd.noise import NoiseOptions, add_noise
    from jnd.profiler import Profiler

    prof = Profiler(mesh)
    out = {}
    for name, light in (("near", "independent"), ("far", "front")):
        noise = add_noise(mesh, options=NoiseOptions(method="jnd", level=1.0, light=light), profiler=prof)
        out[name] = tmp / f"bimba-{name}.ply"
        write_values(out[name], noise.mesh, {}, overwrite=True)
    return out


def _python(code: str, *args) -> float:
    """Best of 3 wall times of ``python -c code args`` (a whole process), in the project folder."""
    import subprocess
    import sys

    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True,
                              cwd=Path(__file__).resolve().parents[1])
        best = min(best, time.perf_counter() - start)
        if proc.returncode != 0:
            raise RuntimeError(f"python -c {code!r}: {proc.stderr.strip()}")
    return best


#: A whole process that imports numba and calls one of jnd's cached functions (what every command that loads a
#: mesh did before the ahead-of-time kernel, jnd/_aot.py), and nothing else; it exits as the jndlab command does,
#: with the collector frozen (experiments.cli.console).
_NUMBA_START = ("import gc, numpy as np; from jnd.union_find import union_with_parity; "
                "union_with_parity(3, np.array([0, 1]), np.array([1, 2]), np.array([0, 1])); gc.freeze()")
#: A whole process that computes both sides' exact distances with point-cloud-utils from samples and meshes
#: saved as .npy (no numba, no mesh parsing, no sampling): the floor of an MRMS through that library.
_PCU_SIDES = ("import sys, numpy as np, point_cloud_utils as pcu; d = np.load(sys.argv[1]); "
              "[pcu.closest_points_on_mesh(d[p], d[v], d[f]) for p, v, f in (('sa', 'vb', 'fb'), ('sb', 'va', 'fa'))]")


def bench_mrms_issue16(tmp: Path) -> None:
    """MRMS whole process, what its start-up costs, and exact closest points of this project against libigl and
    point-cloud-utils."""
    from jnd.mesh import load_mesh
    from jnd.mrms import sample_surface, surface_index

    bimba = load_mesh(MESHES / "bimba.off")
    copies = _noisy_copies(bimba, tmp)
    print(f"MRMS, bimba.off ({bimba.n_vertices} vertices) against JND-noise copies, 200000 samples per mesh")
    _jndlab("mrms", MESHES / "bimba.off", copies["near"])  # numba's cache warm
    for name, path in copies.items():
        dt = min(_jndlab("mrms", MESHES / "bimba.off", path) for _ in range(3))
        _row(f"jndlab mrms bimba.off bimba-{name}.ply (whole process, best of 3)", dt, 1.0)
    t_numpy = _python("import numpy")
    t_mrms = _python("import jnd.mrms, jnd.mesh")
    t_numba = _python(_NUMBA_START)
    print(f"    start-up floor, whole processes, best of 3: python + numpy {t_numpy:.2f} s; + jnd.mrms and jnd.mesh "
          f"imported {t_mrms:.2f} s (the ahead-of-time kernel, jnd/_aot.py: no numba); python, numpy, numba and one "
          f"of jnd's cached numba functions (what the MRMS cost without it) {t_numba:.2f} s  [load average {_load():.2f}]")
    print("closest points, 2 x 200000 queries (both sides of one MRMS), same samples for every library:")
    for name, path in copies.items():
        other = load_mesh(path)
        sa, _ = sample_surface(bimba, 200_000, np.random.default_rng(0))
        sb, _ = sample_surface(other, 200_000, np.random.default_rng(0))
        surface_index(bimba).closest_points(sa[:10])  # numba's cache loaded
        start = time.perf_counter()
        da = surface_index(other).closest_points(sa)[0]
        db = surface_index(bimba).closest_points(sb)[0]
        t_ours = time.perf_counter() - start
        line = f"    {name}: jndlab (BVH over split faces, index builds included) {t_ours:.2f} s"
        try:
            import igl

            start = time.perf_counter()
            ia = igl.point_mesh_squared_distance(sa, other.vertices, other.faces)[0]
            ib = igl.point_mesh_squared_distance(sb, bimba.vertices, bimba.faces)[0]
            t_igl = time.perf_counter() - start
            agree = max(np.abs(np.sqrt(ia) - da).max(), np.abs(np.sqrt(ib) - db).max())
            line += f"; libigl point_mesh_squared_distance {t_igl:.2f} s (max |difference| {agree:.1e})"
        except ImportError:
            line += "; libigl not installed"
        try:
            import point_cloud_utils as pcu

            start = time.perf_counter()
            pa = pcu.closest_points_on_mesh(sa, other.vertices, other.faces.astype(np.int32))[0]
            pb = pcu.closest_points_on_mesh(sb, bimba.vertices, bimba.faces.astype(np.int32))[0]
            t_pcu = time.perf_counter() - start
            agree = max(np.abs(np.abs(pa) - da).max(), np.abs(np.abs(pb) - db).max())
            line += f"; point-cloud-utils {t_pcu:.2f} s (max |difference| {agree:.1e})"
            arrays = tmp / f"pcu-{name}.npz"
            np.savez(arrays, sa=sa, sb=sb, va=bimba.vertices, fa=bimba.faces.astype(np.int32), vb=other.vertices,
                     fb=other.faces.astype(np.int32))
            line += (f"; a whole process doing only point-cloud-utils' two sides (no numba; parsing and sampling "
                     f"not included) {_python(_PCU_SIDES, arrays):.2f} s")
        except ImportError:
            line += "; point-cloud-utils not installed"
        print(line + f"  [load average {_load():.2f}]", flush=True)
    print("    (the sparse uniform grid these replaced: 2.8 s near, 87 s far, at load average 8.7 on 2 cores)")


def bench_match_issue16(tmp: Path) -> None:
    print("noise --match-mrms, bimba.off, level 1 (Profiler, JND noise, uniform and roughness matched), whole process")
    for light in ("independent", "front", "top-left"):
        runs = [_jndlab("noise", MESHES / "bimba.off", "--level", "1", "--match-mrms", "--light", light,
                        "-o", tmp / f"match-{light}.ply", "--overwrite") for _ in range(3)]
        _row(f"jndlab noise bimba.off --level 1 --match-mrms --light {light} (best of 3; runs "
             f"{' '.join(f'{x:.2f}' for x in runs)} s)", min(runs), 5.0)


def bench_validation_stimuli(tmp: Path) -> None:
    """``make validation-stimuli``: the 60 stimuli of protocols/validation-stimuli.tsv, into a scratch folder."""
    src = Path(__file__).resolve().parents[1] / "protocols" / "validation-stimuli.tsv"
    lines = []
    for line in src.read_text(encoding="utf-8").splitlines():
        cells = line.split("\t")
        if len(cells) > 1 and not line.startswith("#") and cells[0] != "reference":
            cells[0] = str((src.parent / cells[0]).resolve())
        lines.append("\t".join(cells))
    work = tmp / "validation"
    work.mkdir()
    (work / "validation-stimuli.tsv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    dt = _jndlab("stimulus-set", work / "validation-stimuli.tsv", "-o", work / "validation-stimuli.tsv", "--overwrite")
    n = sum(1 for _ in (work / "validation-meshes").glob("*.ply"))
    _row(f"make validation-stimuli ({n} stimuli, 5 references, light-independent JND, MRMS matching)", dt, 120.0)


def bench_draco(name: str) -> None:
    from jnd.mesh import load_mesh
    from jnd.profiler import Profiler
    from jnd.quantization import quantization_sweep

    mesh = load_mesh(MESHES / name)
    prof = Profiler(mesh)
    uniform, _ = _timed(f"uniform sweep 6-16 bpc on {name}", None, lambda: quantization_sweep(mesh, profiler=prof))
    draco, _ = _timed(f"Draco sweep 6-16 bpc on {name} (S from Draco's decoded mesh)", None,
                      lambda: quantization_sweep(mesh, profiler=prof, codec="draco"))
    print("    bits: " + "  ".join(f"{b}:S {su:.3g}/{sd:.3g}, {n} B" for b, su, sd, n in
                                   zip(draco.bits, uniform.scores, draco.scores, draco.n_bytes)))
    print(f"    optimal: uniform grid {uniform.optimal_bits} bpc, Draco {draco.optimal_bits} bpc "
          f"({draco.n_bytes[draco.bits.index(draco.optimal_bits)]} bytes); FMPD at those levels "
          f"{uniform.fmpd[uniform.bits.index(uniform.optimal_bits)]:.4f} / "
          f"{draco.fmpd[draco.bits.index(draco.optimal_bits)]:.4f}")


def bench_noise(mesh) -> None:
    from jnd.mrms import MrmsReference
    from jnd.noise import NoiseOptions, add_noise, match_mrms
    from jnd.profiler import Profiler

    print(f"noise ({mesh.source}, {mesh.n_vertices} vertices, light-independent, 64 lights)")
    for direction in ("normal", "random"):
        def go():
            prof = Profiler(mesh)
            return prof, add_noise(mesh, options=NoiseOptions(method="jnd", level=1.0, direction=direction, seed=1),
                                   profiler=prof)

        (prof, noise), _ = _timed(f"JND noise, level 1, {direction} direction (Profiler + JND + Eq. 13)", 15.0, go)
        vis = prof.visibility(noise.displacements, light="independent")
        err = np.abs(np.linalg.norm(noise.displacements, axis=1) - noise.magnitude).max()
        print(f"    max | ||disp|| - M | = {err:.2g} model units; level-1 visibility: max {np.nanmax(vis):.5f}, "
              f"median {np.nanmedian(vis):.4f}, vertices above 0.955: {int(np.sum(vis > 0.955))}")
    prof = Profiler(mesh)
    for level in (1.0, 2.0):
        jo = NoiseOptions(method="jnd", level=level, seed=1)
        ref = MrmsReference(mesh)
        jn = add_noise(mesh, options=jo, profiler=prof)

        def go():
            return {m: match_mrms(mesh, m, jnd_options=jo, profiler=prof, jnd_noise=jn, reference=ref)
                    for m in ("uniform", "roughness")}

        res, _ = _timed(f"--match-mrms at level {level:g} (uniform + roughness)", None, go)
        jm = res["uniform"].jnd_mrms
        print(f"    MRMS ({jm.n_samples} samples per mesh): jnd {jm.mrms:.4e} +- {jm.stderr:.1e}; "
              + "; ".join(f"{m} {r.mrms.mrms:.4e} +- {r.mrms.stderr:.1e} (beta {r.noise.options.level:.4g}, "
                          f"{r.iterations} it.)" for m, r in res.items())
              + f"; largest: {'jnd' if all(r.mrms.mrms < jm.mrms for r in res.values()) else 'NOT jnd'}")


def bench_mrms(mesh) -> None:
    from jnd.mrms import mrms

    print(f"MRMS ({mesh.source})")
    moved = mesh.with_vertices(mesh.vertices + 1e-3 * mesh.diagonal() * np.array([0.0, 0.0, 1.0]))
    r, _ = _timed("mrms(horse, horse + 0.001 diag along z), 200000 samples per mesh", None, lambda: mrms(mesh, moved))
    print(f"    MRMS {r.mrms:.5e} +- {r.stderr:.1e}; mrms(A, A) = {mrms(mesh, mesh).mrms:.1e}")


def bench_quantize(name: str, *, budget: float | None) -> None:
    from jnd.mesh import load_mesh
    from jnd.quantization import quantization_sweep

    mesh = load_mesh(MESHES / name)
    sweep, _ = _timed(f"quantization sweep 6-16 bpc on {name} (Profiler included)", budget,
                      lambda: quantization_sweep(mesh))
    table = "  ".join(f"{b}:{s:.3g}" for b, s in zip(sweep.bits, sweep.scores))
    i = sweep.bits.index(sweep.optimal_bits)
    print(f"    S: {table}")
    print(f"    monotone {sweep.monotone}; optimal {sweep.optimal_bits} bpc (S {sweep.scores[i]:.4f}; "
          f"{sweep.scores[i - 1]:.4f} at {sweep.bits[i - 1]})")


def main() -> None:
    import tempfile

    from jnd.mesh import load_mesh

    # Compile (or load the cached) numba kernels before timing.
    from jnd.profiler import Profiler

    cow = load_mesh(MESHES / "cow.obj")
    Profiler(cow).thresholds(light="independent")
    horse = load_mesh(MESHES / "horse.ply")
    print(f"(load average at start {_load():.2f}; {os.cpu_count()} cores)")
    with tempfile.TemporaryDirectory() as tmp:
        bench_mrms_issue16(Path(tmp))
        bench_match_issue16(Path(tmp))
        bench_validation_stimuli(Path(tmp))
    bench_draco("bimba.off")
    bench_noise(horse)
    bench_mrms(horse)
    bench_quantize("horse.ply", budget=60.0)
    bench_quantize("bimba.off", budget=None)
    bench_quantize("nefertiti.obj", budget=None)
