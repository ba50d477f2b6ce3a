"""The ahead-of-time kernel (jnd._aot) and its forked lanes (jnd._forked): the same results as numba's
functions bit for bit, a profile process without numba, arguments it was not compiled for sent to numba,
and workers that fail or outlive an interrupted parent handled."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from jnd import _aot, _forked
from jnd.profiler import Profiler
from jnd.search import SearchOptions


@pytest.fixture(scope="module")
def built():
    """The build for this checkout: ``make install`` made it (jnd.warmup); made here when the sources
    changed since (a developer's edit), so that the comparisons below always run."""
    if _aot.load() is None:
        _aot._LOADED.clear()
        _aot.build()
    module = _aot.load()
    assert module is not None, f"no ahead-of-time build at {_aot.path()}"
    return module


def _jit_only(monkeypatch):
    monkeypatch.setitem(_aot._LOADED, "module", None)


def _results(profiler, **query):
    r = profiler.thresholds(**query)
    return r.jnd, r.flags, r.visibility, r.evaluations


CASES = [
    ("buste.off", dict(light="front")),
    ("buste.off", dict(light="independent", n_lights=32, direction="tangent", n_tangent=3)),
    ("buste.off", dict(light="top-left", options=SearchOptions(search="bisection"))),
    ("cow.obj", dict(light="independent", n_lights=16, direction="random", seed=4)),
    ("horse.ply", dict(light="front")),
]


@pytest.mark.parametrize("name,query", CASES, ids=[f"{n}-{i}" for i, (n, _) in enumerate(CASES)])
def test_the_ahead_of_time_kernel_equals_numbas_bit_for_bit(built, mesh_path, monkeypatch, name, query):
    profiler = Profiler(mesh_path(name))
    aot = _results(profiler, **query)
    _jit_only(monkeypatch)
    jit = _results(profiler, **query)
    for a, b in zip(aot, jit):
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    assert np.isfinite(aot[0]).mean() > 0.99  # a real profile (horse.ply: every vertex referenced)


def test_the_forked_lanes_equal_one_process_bit_for_bit(built, mesh_path, monkeypatch):
    profiler = Profiler(mesh_path("buste.off"))
    query = dict(light="independent", n_lights=16)
    monkeypatch.setattr(_forked, "worker_count", lambda: 1)
    serial = _results(profiler, **query)
    monkeypatch.setattr(_forked, "worker_count", lambda: 3)  # 4 lanes over 3 processes
    forked = _results(profiler, **query)
    for a, b in zip(serial, forked):
        assert np.array_equal(a, b, equal_nan=True)


def test_the_ahead_of_time_closest_points_equal_numbas_bit_for_bit(built, mesh_path, monkeypatch):
    from jnd.mesh import load_mesh
    from jnd.mrms import mrms, sample_surface, surface_index

    cow = load_mesh(mesh_path("cow.obj"))
    rng = np.random.default_rng(7)
    far = cow.with_vertices(cow.vertices + 0.02 * rng.standard_normal(cow.vertices.shape))  # spikes: long faces

    def compute():
        points, faces = sample_surface(far, 30_000, np.random.default_rng(1))
        return (points, faces, *surface_index(cow).closest_points(points), mrms(cow, far, n_samples=20_000).mrms)

    aot = compute()
    _jit_only(monkeypatch)
    jit = compute()
    for a, b in zip(aot, jit):
        assert np.array_equal(a, b)
    assert aot[-1] > 1e-3  # a real distance (2 % of a unit noise on a model of about unit size)


PROFILE_CHILD = r"""
import json, sys, time
start = time.perf_counter()
from experiments.cli import main
status = main(["profile", sys.argv[1], "-o", sys.argv[2]])
print(json.dumps({"status": status, "numba": "numba" in sys.modules, "llvmlite": "llvmlite" in sys.modules}))
"""


def test_a_profile_process_imports_no_numba(built, mesh_path, tmp_path):
    res = subprocess.run([sys.executable, "-c", PROFILE_CHILD, str(mesh_path("horse.ply")), str(tmp_path / "h.npy")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out == {"status": 0, "numba": False, "llvmlite": False}
    jnd = np.load(tmp_path / "h.npy")
    assert jnd.shape == (48485,) and np.all(np.isfinite(jnd))  # horse.ply's vertices (its file header)


MRMS_CHILD = r"""
import json, sys
from experiments.cli import main
status = main(["mrms", sys.argv[1], sys.argv[2], "--json"])
print(json.dumps({"status": status, "numba": "numba" in sys.modules}))
"""


def test_an_mrms_process_imports_no_numba(built, mesh_path):
    res = subprocess.run([sys.executable, "-c", MRMS_CHILD, str(mesh_path("bimba.off")), str(mesh_path("bimba.off"))],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    lines = res.stdout.strip().splitlines()
    assert json.loads(lines[-1]) == {"status": 0, "numba": False}
    assert json.loads("\n".join(lines[:-1]))["mrms"] < 1e-12  # a mesh against itself


def test_arguments_it_was_not_compiled_for_go_to_numba(built):
    union = _aot.function("union_with_parity")
    a, b, same = np.array([0, 1]), np.array([1, 2]), np.array([0, 1])
    expected = _aot.jit("union_with_parity")(3, a, b, same)
    # three faces in a chain, the second edge traversed the same way by both faces: face 2 flips
    assert [x.tolist() for x in expected] == [[0, 0, 0], [0, 0, 1], [False, False]]
    for args in [(3, a, b, same),                                  # the compiled kinds
                 (3, a.astype(np.int32), b, same),                 # int32: misread by the compiled wrapper
                 (3, np.array([[0, 1]])[0], b, same[::1]),         # a row of a 2-d array (contiguous)
                 (np.int32(3), a, b, same)]:                       # a numpy integer count
        got = union(*args)
        assert [x.tolist() for x in got] == [x.tolist() for x in expected]
    assert _aot.matches("union_with_parity", (3, a, b, same))
    assert not _aot.matches("union_with_parity", (3, a.astype(np.int32), b, same))
    assert not _aot.matches("union_with_parity", (3, np.arange(4)[::2], b, same))  # not C-contiguous
    assert not _aot.matches("union_with_parity", (True, a, b, same))  # a bool is not a count
    assert not _aot.matches("union_with_parity", (3, a[None], b, same))  # 2-d


def test_the_key_changes_with_a_source_byte(tmp_path, monkeypatch):
    for name in _aot.SOURCES:
        (tmp_path / name).write_bytes((_aot._HERE / name).read_bytes())
    monkeypatch.setattr(_aot, "_HERE", tmp_path)
    before = _aot.key()
    kernel = tmp_path / "kernel.py"
    kernel.write_bytes(kernel.read_bytes() + b"\n")
    assert _aot.key() != before
    assert len(before) == 16 and int(before, 16) >= 0


def test_jndlab_aot_0_turns_it_off(monkeypatch):
    monkeypatch.setenv("JNDLAB_AOT", "0")
    monkeypatch.setattr(_aot, "_LOADED", {})
    assert _aot.load() is None
    assert _aot.function("union_with_parity") is _aot.jit("union_with_parity")


def _fill(w, n, out, fail_in):
    """out[i] = i * i for the items of worker ``w`` of ``n`` (every n-th from w); worker ``fail_in`` raises."""
    if w == fail_in:
        raise RuntimeError("a worker that fails")
    for i in range(w, out.size, n):
        out[i] = i * i


def test_a_failed_worker_is_computed_again_by_the_parent():
    out = _forked.shared_empty(100, np.int64)
    resets = []
    _forked.run_lanes(_fill, 3, (out, 1), reset=lambda: resets.append(out.copy()))
    assert out.tolist() == [i * i for i in range(100)]
    assert len(resets) == 1  # one reset, after the workers: worker 1's items were missing then
    assert resets[0][1] == 0 and resets[0][2] == 4 and resets[0][0] == 0


def test_the_workers_write_what_the_parent_reads():
    out = _forked.shared_empty(1000, np.int64)
    _forked.run_lanes(_fill, 4, (out, -1))
    assert out.tolist() == [i * i for i in range(1000)]


def _hang(w, n, pids):
    if w == 0:
        deadline = time.monotonic() + 10
        while pids[1] == 0 and time.monotonic() < deadline:  # the worker has started
            time.sleep(0.01)
        raise KeyboardInterrupt
    pids[w] = os.getpid()
    time.sleep(60)


def test_an_interrupted_parent_leaves_no_worker_running():
    pids = _forked.shared_empty(2, np.int64)
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        _forked.run_lanes(_hang, 2, (pids,))
    assert time.monotonic() - start < 30
    assert pids[1] > 0
    with pytest.raises(ProcessLookupError):
        os.kill(int(pids[1]), 0)  # killed and reaped


def test_worker_count_follows_numba_or_the_environment(monkeypatch):
    import numba

    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert _forked.worker_count() == 1
    finally:
        numba.set_num_threads(before)
    assert _forked.worker_count() == before
    # a process without numba: NUMBA_NUM_THREADS, as numba's own default would be
    code = "import sys; from jnd._forked import worker_count; print(worker_count(), 'numba' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "NUMBA_NUM_THREADS": "3"})
    assert res.stdout.split() == ["3", "False"], res.stderr[-2000:]
