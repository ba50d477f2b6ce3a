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
loops (:mod:`jnd._aot`: a profile or MRMS process then imports no numba at all), checks it in another
process against numba's functions on the same sphere (:func:`aot_digest`), and installs it only then; a
build that cannot be made (no C compiler) or that differs is left out, and numba's functions serve as before.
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


def aot_digest() -> dict:
    """What the ahead-of-time module and numba's functions must agree on, on the warm-up sphere: a hash of the
    orientation, the profiles (fixed and light-independent, tangent directions, bisection) and an MRMS with
    its closest points; and whether numba was imported (it must not be, where the module serves)."""
    import hashlib

    import numpy as np

    from . import _aot
    from .mrms import mrms, sample_surface, surface_index
    from .profiler import Profiler
    from .search import SearchOptions

    sphere = _sphere()
    noisy = sphere.with_vertices(sphere.vertices + 1e-2 * np.random.default_rng(2).standard_normal(sphere.vertices.shape))
    profiler = Profiler(sphere)
    h = hashlib.sha256(sphere.faces.tobytes())
    for query in (dict(light="front"), dict(light="independent", n_lights=4), dict(direction="tangent", n_tangent=2),
                  dict(light="top-left", options=SearchOptions(search="bisection"))):
        result = profiler.thresholds(**query)
        h.update(result.jnd.tobytes() + result.flags.tobytes() + result.evaluations.tobytes())
    points = sample_surface(noisy, 3000, np.random.default_rng(3))[0]
    for array in surface_index(sphere).closest_points(points):
        h.update(np.ascontiguousarray(array).tobytes())
    h.update(np.float64(mrms(sphere, noisy, n_samples=3000).mrms).tobytes())
    return {"digest": h.hexdigest(), "numba": "numba" in sys.modules, "aot": _aot.load() is not None}


def build_ahead_of_time() -> str:
    """Build :mod:`jnd._aot`'s module, check it in another process against numba's functions here (the same
    digest, :func:`aot_digest`, and no numba imported there), and install it only then: one line saying what
    was done (a build that cannot be made or that differs is left out, and numba's functions serve)."""
    import json
    import os
    import subprocess
    import tempfile
    from pathlib import Path

    from . import _aot

    start = time.perf_counter()
    folder = _aot.path().parent
    folder.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".aot-") as tmp:
        try:
            built = _aot.compile_into(Path(tmp))
        except Exception as exc:  # no C compiler, no Python headers...: the JIT serves, as before
            return f"jnd.warmup: the ahead-of-time kernel was not built ({type(exc).__name__}: {exc}); numba's serve"
        env = {**os.environ, "JNDLAB_AOT_FILE": str(built)}
        env.pop("JNDLAB_AOT", None)
        child = subprocess.run([sys.executable, "-m", "jnd.warmup", "--aot-digest"], capture_output=True, text=True,
                               env=env)
        _aot._LOADED["module"] = None
        jit = aot_digest()["digest"]
        try:
            got = json.loads(child.stdout.strip().splitlines()[-1])
        except (ValueError, IndexError):
            got = None
        if child.returncode != 0 or got is None or not got["aot"] or got["numba"] or got["digest"] != jit:
            detail = (child.stderr.strip().splitlines() or ["no output"])[-1] if got is None else json.dumps(got)
            return f"jnd.warmup: the ahead-of-time kernel differed from numba's or failed ({detail}); not installed"
        target = _aot.install(built)
    return f"jnd.warmup: ahead-of-time kernel {target.name} built, checked and installed in {time.perf_counter() - start:.1f} s"


def main() -> int:
    from . import _aot

    if sys.argv[1:] == ["--aot-digest"]:  # the check of a build, in its own process (build_ahead_of_time)
        import json

        print(json.dumps(aot_digest()))
        return 0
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
