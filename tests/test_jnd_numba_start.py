"""jnd/_numba.py loads cached functions without starting numba's whole CPU target (0.35-0.5 s of every
process), starts that target, when a compilation needs it, without importing scipy.linalg (0.25 s and
13 MiB), and leaves scipy.linalg and numba's BLAS functions working.  (The profile processes here run
numba's functions: JNDLAB_AOT=0 turns the ahead-of-time kernel of jnd._aot off, which imports no numba.)"""

from __future__ import annotations

import json
import subprocess
import sys

# A fresh process: pytest's own process has long imported scipy and started numba's target. With
# "whole" as its second argument, the child starts numba's whole target first, as numba itself would.
CHILD = r"""
import hashlib, json, sys
import numpy as np
if sys.argv[2] == "whole":
    import numba
    from numba.core.registry import cpu_target
    cpu_target.target_context.refresh()
from jnd._numba import LAZY_ENVIRONMENTS, LAZY_TARGET, numba
from jnd.mesh import load_mesh
from jnd.profiler import Profiler
from jnd.warmup import cache_misses
mesh = load_mesh(sys.argv[1])
profiler = Profiler(mesh)
jnd_front = profiler.thresholds(light="front").jnd
jnd_lights = profiler.thresholds(light="independent", n_lights=8).jnd
out = {"lazy": LAZY_TARGET and LAZY_ENVIRONMENTS, "misses": sum(cache_misses().values()),
       "arraymath_after_profile": "numba.np.arraymath" in sys.modules,
       "arrayobj_after_profile": "numba.np.arrayobj" in sys.modules,
       "jnd_sha": hashlib.sha256(jnd_front.tobytes() + jnd_lights.tobytes()).hexdigest(),
       "median_jnd": float(np.nanmedian(jnd_front))}
add_one = numba.njit(lambda x: x + 1.0)  # not in any cache: numba compiles it, which needs the whole target
out["compiled"] = add_one(1.0)
out["arraymath_after_compile"] = "numba.np.arraymath" in sys.modules
out["scipy_linalg_after_compile"] = "scipy.linalg" in sys.modules
import scipy.linalg
from scipy.linalg import cython_blas
out["scipy_solve"] = scipy.linalg.solve(np.array([[2.0, 0.0], [0.0, 4.0]]), np.array([2.0, 2.0])).tolist()
out["cython_blas"] = hasattr(cython_blas, "__pyx_capi__")
dot = numba.njit(lambda a, b: np.dot(a, b))
a = np.arange(12.0).reshape(3, 4)
out["dot_matches_numpy"] = bool(np.array_equal(dot(a, a.T), a @ a.T))
print(json.dumps(out))
"""


def _child(mesh, start):
    import os

    # numba's functions, not the ahead-of-time kernel (jnd._aot), which would not import numba at all
    res = subprocess.run([sys.executable, "-c", CHILD, str(mesh), start], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "JNDLAB_AOT": "0"})
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_cached_functions_load_without_the_whole_target_and_give_the_same_jnds(mesh_path):
    lazy = _child(mesh_path("buste.off"), "lazy")
    whole = _child(mesh_path("buste.off"), "whole")
    assert lazy["lazy"] and whole["lazy"]
    # make install warms the cache (python -m jnd.warmup): every signature loads from it
    assert lazy["misses"] == 0, "numba compiled signatures: run python -m jnd.warmup after editing compiled code"
    assert not lazy["arraymath_after_profile"]  # the profile ran compiled code without numba's registries
    assert whole["arraymath_after_profile"]
    # the environments of numba's array helpers rebuilt without importing numba.np.arrayobj
    assert not lazy["arrayobj_after_profile"] and whole["arrayobj_after_profile"]
    assert lazy["jnd_sha"] == whole["jnd_sha"]  # fixed and 8-light JNDs bit for bit the same
    assert lazy["median_jnd"] > 0.0


def test_a_compilation_starts_the_target_without_scipy_linalg_and_it_still_works_after(mesh_path):
    out = _child(mesh_path("buste.off"), "lazy")
    assert out["compiled"] == 2.0
    assert out["arraymath_after_compile"]  # the compilation started the whole target...
    assert not out["scipy_linalg_after_compile"]  # ...without scipy.linalg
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
    base["JNDLAB_AOT"] = "0"  # numba's parallel kernel (the ahead-of-time one, jnd._aot, starts no OpenMP)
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


# A function of the user's, cached by a process whose numba environments jnd._numba rebuilt, loads from that
# cache in the next process and computes the same; its entry names numba's array helpers too.
CACHED_MODULE = """
import numpy as np
import numba

@numba.njit(cache=True)
def ramp(n):
    out = np.zeros(n)
    for i in range(n):
        out[i] = np.arange(i + 1).sum()
    return out
"""
CACHE_CHILD = r"""
import json, sys
import numpy as np
from jnd.union_find import union_with_parity
union_with_parity(3, np.array([0, 1]), np.array([1, 2]), np.array([0, 1]))  # jnd's cached code, loaded first
lazy = "numba.np.arrayobj" not in sys.modules
sys.path.insert(0, sys.argv[1])
import user_module
print(json.dumps({"ramp": user_module.ramp(5).tolist(), "hits": sum(user_module.ramp.stats.cache_hits.values()),
                  "misses": sum(user_module.ramp.stats.cache_misses.values()), "lazy_before": lazy}))
"""


def test_a_cache_written_beside_jnds_environments_loads_in_the_next_process(tmp_path):
    (tmp_path / "user_module.py").write_text(CACHED_MODULE)
    runs = []
    for _ in range(2):
        res = subprocess.run([sys.executable, "-c", CACHE_CHILD, str(tmp_path)], capture_output=True, text=True,
                             timeout=300)
        assert res.returncode == 0, res.stderr[-2000:]
        runs.append(json.loads(res.stdout.strip().splitlines()[-1]))
    # sum(range(i + 1)) for i = 0..4: 0, 1, 3, 6, 10
    assert runs[0]["lazy_before"] and runs[1]["lazy_before"]  # jnd's function loaded with lazy environments
    assert runs[0]["ramp"] == runs[1]["ramp"] == [0.0, 1.0, 3.0, 6.0, 10.0]
    assert runs[0]["misses"] == 1 and runs[0]["hits"] == 0  # compiled and written by the first process
    assert runs[1]["hits"] == 1 and runs[1]["misses"] == 0  # loaded from that cache by the second
