"""jnd/_numba.py starts numba's CPU target without importing scipy.linalg (0.25 s and 13 MiB of every
process that touches a mesh), and leaves scipy.linalg and numba's BLAS functions working."""

from __future__ import annotations

import json
import subprocess
import sys

# A fresh process: pytest's own process has long imported scipy (the hiding would not apply).
CHILD = r"""
import json, sys
import numpy as np
from jnd.mesh import load_mesh
from jnd.profiler import Profiler
mesh = load_mesh(sys.argv[1])
jnd_front = Profiler(mesh).thresholds(light="front").jnd
out = {"scipy_linalg_after_profile": "scipy.linalg" in sys.modules,
       "arraymath_loaded": "numba.np.arraymath" in sys.modules,
       "median_jnd": float(np.nanmedian(jnd_front))}
import scipy.linalg
from scipy.linalg import cython_blas
out["scipy_solve"] = scipy.linalg.solve(np.array([[2.0, 0.0], [0.0, 4.0]]), np.array([2.0, 2.0])).tolist()
out["cython_blas"] = hasattr(cython_blas, "__pyx_capi__")
from jnd._numba import numba
dot = numba.njit(lambda a, b: np.dot(a, b))
a = np.arange(12.0).reshape(3, 4)
out["dot_matches_numpy"] = bool(np.array_equal(dot(a, a.T), a @ a.T))
print(json.dumps(out))
"""


def test_a_profile_process_never_imports_scipy_linalg_and_it_still_works_after(mesh_path):
    res = subprocess.run([sys.executable, "-c", CHILD, str(mesh_path("buste.off"))], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["arraymath_loaded"]  # the target was started (the profile ran compiled code)...
    assert not out["scipy_linalg_after_profile"]  # ...without scipy.linalg
    assert out["median_jnd"] > 0.0
    # diag(2, 4) x = (2, 2)  ->  x = (1, 0.5)
    assert out["scipy_solve"] == [1.0, 0.5]
    assert out["cython_blas"]
    assert out["dot_matches_numpy"]  # np.dot asks for BLAS when it is compiled, and finds it then


# libgomp reads its spin count from the environment when it loads: jnd._numba must set it before that.
SPIN_CHILD = r"""
import json, os, sys
def gomp_loaded():
    with open("/proc/self/maps") as f:
        return "libgomp" in f.read()
from jnd import _numba
out = {"spin": os.environ.get("GOMP_SPINCOUNT"), "gomp_loaded_at_import": gomp_loaded()}
from jnd.profiler import Profiler
Profiler(sys.argv[1]).thresholds(light="independent", n_lights=4)  # a parallel kernel call
out["gomp_loaded_after_profile"] = gomp_loaded()
print(json.dumps(out))
"""


def _spin_child(mesh, **env):
    import os

    base = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    res = subprocess.run([sys.executable, "-c", SPIN_CHILD, str(mesh)], capture_output=True, text=True, timeout=300,
                         env={**base, **env})
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_idle_openmp_threads_spin_briefly_unless_the_user_chose_a_policy(mesh_path):
    from jnd._numba import SPIN_COUNT

    out = _spin_child(mesh_path("bimba.off"))
    # set before libgomp loads (it loads at the first parallel call, and reads the variable then)
    assert out == {"spin": SPIN_COUNT, "gomp_loaded_at_import": False, "gomp_loaded_after_profile": True}
    assert _spin_child(mesh_path("bimba.off"), OMP_WAIT_POLICY="ACTIVE")["spin"] is None
    assert _spin_child(mesh_path("bimba.off"), GOMP_SPINCOUNT="77")["spin"] == "77"
