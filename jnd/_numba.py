"""numba, started for jndlab: cached functions load without numba's whole CPU target, and the target, when
a compilation needs it, starts without importing ``scipy.linalg`` (every jnd module that compiles
code imports numba from here: ``from ._numba import numba``).

The first compiled call of a process starts numba's CPU target, which imports
``numba.np.arraymath``; that module's import runs ``_check_blas()``, an ``import
scipy.linalg.cython_blas`` that loads all of ``scipy.linalg``: 0.25 s and 13 MiB of every jndlab
process that touches a mesh (measured with ``python -X importtime`` and ``ru_maxrss``; nothing else
on the profile's path imports scipy).  Its only use is to choose, inside numba, between BLAS and a
plain loop for ``np.correlate`` / ``np.convolve`` (``arraymath._HAVE_BLAS``); jndlab's compiled code
calls neither (nor ``np.dot``, which asks for BLAS again when it is compiled, and then finds it).

(Where the install built it, the ahead-of-time module of :mod:`jnd._aot` runs the profile's search, the
orientation and the MRMS without importing numba at all; what follows is for the functions numba runs: the
simplification, visibilities, traces, and every one of them where that build is missing.)

So the target's first refresh runs with that one module hidden from the import system
(``sys.modules[name] = None`` makes ``import name`` fail at once, without importing its parents), and
the entry is removed straight after: ``scipy.linalg`` imports normally later in the process.  When
``scipy.linalg`` or the target is already loaded, this changes nothing.

**Loading from the cache without starting the whole target.**  That refresh imports and installs
every one of numba's typing and lowering registries (``numba.cpython.*``, ``numba.np.*``, the typed
containers, ...): 0.35-0.5 s of every process, measured on ``jndlab profile horse.ply`` (whole process
1.6-2.3 s -> 1.3-1.9 s, alternated runs).  A compilation needs them; loading a compiled function
from numba's cache does not: it unpickles the object code, links it and builds the entry point, and
needs only numba's runtime (NRT, the memory manager of arrays) started.  numba's
``Cache.load_overload`` refreshes the whole context anyway ("to ensure it is initialized"); here it
starts only the runtime and loads.  A signature the cache lacks compiles as before, and numba's
compiler then refreshes the context itself (with ``scipy.linalg.cython_blas`` hidden, as above).
This replaces a method of numba's ``Cache`` (as numba 0.68 has it); if numba's
internals differ, nothing is replaced and every process starts the whole target, as numba does.
``tests/test_jnd_numba_start.py`` checks that a profile process loads every function without the
registries and gives the same JNDs as one that starts the whole target.

**Environments without their modules.**  A compiled function's cache entry names, for every numba function
compiled into it, the module whose globals its *environment* holds (the run-time home of its Python
constants), and numba's ``environment._rebuild_env`` imports that module to fill them in as the entry loads.
For the array helpers every jnd function uses (``np.empty``, ``np.zeros``, ``np.arange``) that module is
``numba.np.arrayobj``, whose import pulls in ``numba.cpython.unicode``, ``numba.cpython.charseq`` and seven
more of numba's modules: 49-53 ms of every process that loads a cached function (measured, the import alone,
after starting the runtime and with ``numpy.ma`` already imported), and nothing else on the profile's or the
MRMS's path imports them.  Compiled code in nopython mode never reads those globals (they are frozen into the
code as constants when it compiles; its environment's run-time constants are the ``consts`` the entry
carries), so an environment of one of numba's own modules that is not imported yet gets globals holding only
the module's ``__name__`` (what numba's ``can_cache`` and pickling read); jnd's own modules, and numba's
already imported, are rebuilt by numba as before.  (A cache entry written in such a process names this
module's :func:`_rebuild_env`; loading it imports ``jnd._numba``, as every jnd module that compiles code
does.)  ``jndlab mrms bimba.off`` against its JND-noise copy, whole process: 0.965 -> 0.920 s fastest,
1.062 -> 0.979 s median of 10 alternated runs; the profiles hash the same.

**Waiting threads.**  numba's parallel loops run on GNU OpenMP (``libgomp``), whose idle threads
spin for ``GOMP_SPINCOUNT`` = 300,000 iterations after every parallel call before they sleep.
Alone on the machine that costs nothing; but when two processes share the cores (two jndlab
commands, the demo's parallel stages, a test run, a benchmark on a loaded machine), each one's
spinning threads take the cores the other needs.  Measured on this 2-core machine (the light-
independent profile of stanford-bunny.obj 4 times, then 300 small queries): 1.38 s alone; two
such processes at once 9.5 s each with the default, 2.4 s with ``GOMP_SPINCOUNT=3000`` and 2.2 s
with ``OMP_WAIT_POLICY=PASSIVE`` (no spinning), which however makes the simplification's many
small parallel calls about 8 % slower alone (buste.off subdivided: 17.0 s default, 17.4 s at
3000, 18.4 s passive).  So unless the user chose a policy (``OMP_WAIT_POLICY`` or
``GOMP_SPINCOUNT`` in the environment), the spin count is set to :data:`SPIN_COUNT` here, before
numba loads ``libgomp`` (at its first parallel call; libgomp reads the environment when it loads).

**Sharing a parallel loop's items.**  numba's ``prange`` gives each thread an equal share of the items up
front, so a thread whose share costs more, or whose core the machine gives to someone else for a while,
keeps the others waiting at the loop's end.  jndlab's parallel loops (the profile's search, the
simplification's edge JNDs, the closest points) walk their items in lanes that take them as they go
(:func:`lane_walk`).  Measured, the 64-light profile of horse.ply, CPU time over twice the wall time of
the search: 0.917-0.986 with equal shares, 0.993-0.996 in lanes (alternated runs).
"""

from __future__ import annotations

import os
import sys
import weakref

import numba

#: ``GOMP_SPINCOUNT`` of jndlab's processes unless the environment sets a wait policy (see above).
SPIN_COUNT = "3000"
if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
    os.environ["GOMP_SPINCOUNT"] = SPIN_COUNT

_HIDDEN = "scipy.linalg.cython_blas"


def _refresh_hiding_blas(context) -> None:
    """The target context's first whole refresh, with ``scipy.linalg.cython_blas`` hidden (see above)."""
    context.__dict__.pop("refresh", None)  # later calls go to numba's own method
    if _HIDDEN in sys.modules or "numba.np.arraymath" in sys.modules:
        context.refresh()
        return
    sys.modules[_HIDDEN] = None
    try:
        context.refresh()  # loads every registry, arraymath among them
    finally:
        if sys.modules.get(_HIDDEN, False) is None:
            del sys.modules[_HIDDEN]


def _load_overload(self, sig, target_context):
    """numba's ``Cache.load_overload`` with only the runtime started instead of the whole target."""
    from numba.core.runtime import rtsys

    rtsys.initialize(target_context)  # returns at once after the first time
    with self._guard_against_spurious_io_errors():
        return self._load_overload(sig, target_context)


def _install() -> bool:
    """Hook the first refresh and the cache's loading; False (nothing changed) if numba differs."""
    from numba.core import caching
    from numba.core.registry import cpu_target
    from numba.core.runtime import rtsys

    context = cpu_target.target_context
    cache = getattr(caching, "Cache", None)
    if not (callable(getattr(cache, "_load_overload", None)) and hasattr(cache, "_guard_against_spurious_io_errors")
            and callable(getattr(rtsys, "initialize", None)) and "refresh" not in vars(context)):
        return False
    context.refresh = lambda: _refresh_hiding_blas(context)
    cache.load_overload = _load_overload
    return True


#: True when cached functions load without the whole target (see above).
LAZY_TARGET = _install()


def _rebuild_env(modname, consts, env_name):
    """numba's ``environment._rebuild_env``, without importing one of numba's own modules (see above)."""
    from numba.core.environment import Environment, lookup_environment

    if not (isinstance(modname, str) and modname.startswith("numba.")) or modname in sys.modules:
        return _NUMBAS_REBUILD_ENV(modname, consts, env_name)
    env = lookup_environment(env_name)
    if env is not None:
        return env
    env = Environment({"__name__": modname})
    env.consts[:] = consts
    env.env_name = env_name
    Environment._memo[env_name] = env
    return env


def _install_env() -> bool:
    """Rebuild environments with :func:`_rebuild_env` (cache entries name it when they load); False (nothing
    changed) if numba differs."""
    from numba.core import environment

    if not (callable(getattr(environment, "_rebuild_env", None))
            and callable(getattr(environment, "lookup_environment", None))
            and isinstance(getattr(environment.Environment, "_memo", None), weakref.WeakValueDictionary)):
        return False
    global _NUMBAS_REBUILD_ENV
    _NUMBAS_REBUILD_ENV = environment._rebuild_env
    environment._rebuild_env = _rebuild_env
    return True


_NUMBAS_REBUILD_ENV = None
#: True when environments of numba's own modules are rebuilt without importing them (see above).
LAZY_ENVIRONMENTS = _install_env()


def lane_count() -> int:
    """Lanes of :func:`lane_walk` for numba's threads now (:func:`jnd._forked.lane_count`).  Passed to the compiled
    loops as an argument (``numba.get_num_threads`` inside them would keep them out of numba's cache)."""
    from ._forked import lane_count as lanes_for

    return lanes_for(numba.get_num_threads())


@numba.njit(cache=True, inline="always")
def lane_walk(lane, n_lanes, n):
    """Lane ``lane``'s walk over items ``[0, n)``: ``(first, stop, step)`` for ``range``.

    Dynamic balance without atomics (numba has none on the CPU; its ``prange`` splits the items evenly
    up front, ``numba.set_parallel_chunksize`` changes nothing here (measured)): the items are cut into
    ``n_lanes / 2`` segments, and the two lanes of a segment walk it from either end, each marking an
    item taken before computing it and stopping at the first item the other has taken.  So a thread that
    runs faster (cheaper items, or its core not shared) takes more of its segment, and every item is
    computed; where both lanes take the same middle item at the same moment it is computed twice, with the
    same result (every item is computed on its own).  With one thread, the first lane takes everything.
    """
    n_seg = n_lanes // 2
    seg = lane // 2
    lo = seg * n // n_seg
    hi = (seg + 1) * n // n_seg
    if lane % 2 == 0:
        return lo, hi, 1
    return hi - 1, lo - 1, -1


@numba.njit(cache=True, inline="always")
def lane_take(taken, i):
    """Take item ``i`` of a :func:`lane_walk` (``taken`` (n,) bool, shared by the lanes): False when the other
    lane of its segment has it (the lane stops: the rest of its walk is done or being done), else mark it taken
    (before computing it) and return True."""
    if taken[i]:
        return False
    taken[i] = True
    return True


__all__ = ["lane_count", "lane_take", "lane_walk", "numba"]
