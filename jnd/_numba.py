"""numba, with its CPU target started without importing ``scipy.linalg`` (every jnd module that compiles
code imports numba from here: ``from ._numba import numba``).

The first compiled call of a process starts numba's CPU target, which imports
``numba.np.arraymath``; that module's import runs ``_check_blas()``, an ``import
scipy.linalg.cython_blas`` that loads all of ``scipy.linalg``: 0.25 s and 13 MiB of every jndlab
process that touches a mesh (measured with ``python -X importtime`` and ``ru_maxrss``; nothing else
on the profile's path imports scipy).  Its only use is to choose, inside numba, between BLAS and a
plain loop for ``np.correlate`` / ``np.convolve`` (``arraymath._HAVE_BLAS``); jndlab's compiled code
calls neither (nor ``np.dot``, which asks for BLAS again when it is compiled, and then finds it).

So the target is started here, once, with that one module hidden from the import system
(``sys.modules[name] = None`` makes ``import name`` fail at once, without importing its parents), and
the entry is removed straight after: ``scipy.linalg`` imports normally later in the process.  When
``scipy.linalg`` or the target is already loaded, this changes nothing.
``tests/test_jnd_numba_start.py`` checks the three claims: a profile process never imports
``scipy.linalg``; it still imports and works afterwards; ``np.dot`` still compiles.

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
"""

from __future__ import annotations

import os
import sys

import numba

#: ``GOMP_SPINCOUNT`` of jndlab's processes unless the environment sets a wait policy (see above).
SPIN_COUNT = "3000"
if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
    os.environ["GOMP_SPINCOUNT"] = SPIN_COUNT

_HIDDEN = "scipy.linalg.cython_blas"


def _start_cpu_target() -> None:
    from numba.core.registry import cpu_target

    if _HIDDEN in sys.modules or "numba.np.arraymath" in sys.modules:
        cpu_target.target_context.refresh()
        return
    sys.modules[_HIDDEN] = None
    try:
        cpu_target.target_context.refresh()  # loads every registry, arraymath among them
    finally:
        if sys.modules.get(_HIDDEN, False) is None:
            del sys.modules[_HIDDEN]


_start_cpu_target()

__all__ = ["numba"]
