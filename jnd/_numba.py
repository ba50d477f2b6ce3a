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
"""

from __future__ import annotations

import sys

import numba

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
