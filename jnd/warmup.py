"""Compile every numba function jndlab uses once, at install time (``make install`` runs ``python -m jnd.warmup``).

numba compiles a function the first time it is called with a new type signature, about 5 s for the
JND kernel, and with ``cache=True`` stores the machine code in the ``__pycache__`` folders beside
the sources, from which every later process loads it in milliseconds.  Running the real code paths
on a small mesh here (the JND profile under a fixed light and light-independently, normal and
tangent directions, both searches, a trace, visibilities, orientation, MRMS, simplification) fills that cache, so that a
user's first ``jndlab profile`` after installing starts computing at once.  Run it again after
editing a numba function: it first deletes every cached compilation of ``jnd`` (numba checks only a
function's own source file, so a function that inlines another module's, as
``jnd.simplification.edge_jnd`` inlines ``jnd.kernel``'s search, would otherwise keep running the old code).

:func:`cache_misses` counts the functions a process had to compile instead of loading:
``benchmarks/bench_startup.py`` checks that a fresh process after the warm-up compiles none.

Then it builds the ahead-of-time module of the JND search, the orientation's union-find and the MRMS's
loops (:mod:`jnd._aot`: a profile or MRMS process then imports no numba at all) and checks it against
numba's functions on the same sphere; a build that cannot be made (no C compiler) or that differs is left out,
and numba's functions serve as before.
"""

from __future__ import annotations

import sys
import time


def _sphere():
    """A bumpy icosphere (642 vertices), wound inward in the file (so that orienting flips it back)."""
    import numpy as np
    import trimesh

    from .mesh import Mesh
    from .orientation import orient

    sphere = trimesh.creation.icosphere(subdivisions=2)
    rng = np.random.default_rng(0)
    vertices = np.asarray(sphere.vertices) * (1.0 + 0.05 * rng.standard_normal((len(sphere.vertices), 1)))
    faces = np.asarray(sphere.faces, dtype=np.int64)
    return orient(Mesh(vertices, faces[:, ::-1], "jnd.warmup sphere"))  # wound inward: flipped back


def exercise() -> None:
    """Run every numba-compiled code path once on a small sphere."""
    import numpy as np

    from .profiler import Profiler
    from .search import SearchOptions

    mesh = _sphere()
    rng = np.random.default_rng(1)
    profiler = Profiler(mesh)
    for light in ("front", "independent"):
        for direction in ("normal", "tangent"):
            profiler.thresholds(light=light, direction=direction, n_lights=4, n_tangent=2)
        profiler.thresholds(light=light, options=SearchOptions(search="bisection"), n_lights=4)
        profiler.visibility(1e-3 * mesh.vertices, light=light, n_lights=4)
        profiler.trace(0, light=light, n_lights=4)

    from .mrms import MrmsReference, mrms

    noisy = mesh.with_vertices(mesh.vertices + 1e-3 * rng.standard_normal(mesh.vertices.shape))
    mrms(mesh, noisy, n_samples=500)
    MrmsReference(mesh, n_samples=500, seed=0).mrms(noisy)

    from .simplification import SimplifyOptions, simplify

    simplify(mesh, options=SimplifyOptions(light="front", target_vertices=100))
    simplify(mesh, options=SimplifyOptions(light="independent", n_lights=4, target_vertices=100))


def numba_dispatchers() -> dict[str, object]:
    """Every numba dispatcher of the loaded ``jnd`` modules, by ``module.name``."""
    out = {}
    for name, module in list(sys.modules.items()):
        if not name.startswith("jnd.") or module is None:
            continue
        for attr, obj in vars(module).items():
            if hasattr(obj, "stats") and hasattr(obj, "py_func"):
                out[f"{name}.{attr}"] = obj
    return out


def cache_misses() -> dict[str, int]:
    """Signatures compiled (not loaded from the cache) so far in this process, per numba function."""
    misses = {}
    for name, dispatcher in numba_dispatchers().items():
        n = sum(dispatcher.stats.cache_misses.values())
        if n:
            misses[name] = n
    return misses


def clear_cache() -> int:
    """Delete numba's cached compilations of the ``jnd`` package; returns how many files."""
    from pathlib import Path

    root = Path(__file__).resolve().parent
    files = [p for pattern in ("*.nbi", "*.nbc") for p in root.rglob(f"__pycache__/{pattern}")]
    for p in files:
        p.unlink(missing_ok=True)
    return len(files)


def build_ahead_of_time() -> str:
    """Build :mod:`jnd._aot`'s module and check it against numba's functions on the warm-up sphere: one line
    saying what was done (a build that fails or differs is removed: the JIT functions then serve)."""
    import numpy as np

    from . import _aot
    from .profiler import Profiler

    start = time.perf_counter()
    try:
        target = _aot.build()
    except Exception as exc:  # no C compiler, no Python headers...: the JIT serves, as before
        return f"jnd.warmup: the ahead-of-time kernel was not built ({type(exc).__name__}: {exc}); numba's serve"
    from .mrms import mrms

    sphere = _sphere()
    noisy = sphere.with_vertices(sphere.vertices + 1e-2 * np.random.default_rng(2).standard_normal(sphere.vertices.shape))
    profiler = Profiler(sphere)

    def compute():
        return ([(r.jnd, r.flags) for r in (profiler.thresholds(light=light, n_lights=4)
                                            for light in ("front", "independent"))],
                mrms(sphere, noisy, n_samples=5000).mrms)

    _aot._LOADED["module"] = None
    jit = compute()
    _aot._LOADED.clear()
    aot = compute()
    same = aot[1] == jit[1] and all(np.array_equal(a, b) for x, y in zip(jit[0], aot[0]) for a, b in zip(x, y))
    if _aot.load() is None or not same:
        target.unlink(missing_ok=True)
        _aot._LOADED.clear()
        return "jnd.warmup: the ahead-of-time kernel did not load or differed from numba's; removed (numba's serve)"
    return f"jnd.warmup: ahead-of-time kernel {target.name} built and checked in {time.perf_counter() - start:.1f} s"


def main() -> int:
    from . import _aot

    start = time.perf_counter()
    cleared = clear_cache()
    _aot._LOADED["module"] = None  # numba's functions for every path first, so that their cache is complete
    exercise()
    compiled = cache_misses()
    n = len(numba_dispatchers())
    print(f"jnd.warmup: {n} numba functions ready in {time.perf_counter() - start:.1f} s "
          f"({sum(compiled.values())} signatures compiled now, {cleared} stale cache files deleted first)", flush=True)
    print(build_ahead_of_time())
    return 0


if __name__ == "__main__":
    sys.exit(main())
