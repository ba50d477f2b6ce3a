"""The ahead-of-time kernel (jnd._aot) and its forked lanes (jnd._forked): the same results as numba's
functions bit for bit, a profile process without numba, arguments it was not compiled for sent to numba,
and workers that fail or outlive an interrupted parent handled."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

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


def _spy_matches(monkeypatch) -> list:
    """Record every argument check of the ahead-of-time calls (False: that call went to numba instead)."""
    checks, real = [], _aot._matches

    def spy(kinds, args):
        checks.append(real(kinds, args))
        return checks[-1]

    monkeypatch.setattr(_aot, "_matches", spy)
    return checks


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
    checks = _spy_matches(monkeypatch)
    aot = _results(profiler, **query)
    assert checks and all(checks)  # every call through the ahead-of-time kernel, none sent to numba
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

    checks = _spy_matches(monkeypatch)
    aot = compute()
    assert len(checks) >= 4 and all(checks)  # samples, pieces, hierarchy and query lanes, all ahead of time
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
    changed = _aot.key()
    sources, machine = before.split("_")
    assert changed != before and changed.endswith("_" + machine)  # the sources' part changed, the machine's not
    assert len(sources) == len(machine) == 12 and machine == _aot.machine_key()
    monkeypatch.setenv("NUMBA_OPT", "0")  # a code-generation setting
    assert _aot.key() not in (before, changed)


def test_installing_a_build_removes_this_machines_older_ones_only(tmp_path, monkeypatch):
    monkeypatch.setattr(_aot, "_HERE", tmp_path)
    for name in _aot.SOURCES:
        (tmp_path / name).write_bytes((Path(_aot.__file__).parent / name).read_bytes())
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    suffix = _aot._suffix()
    older = cache / f"_jnd_aot_000000000000_{_aot.machine_key()}{suffix}"        # this machine, other sources
    other_cpu = cache / f"_jnd_aot_000000000000_ffffffffffff{suffix}"          # another CPU sharing the folder
    other_python = cache / f"_jnd_aot_000000000000_{_aot.machine_key()}.cpython-312-x86_64-linux-gnu.so"
    for f in (older, other_cpu, other_python):
        f.write_bytes(b"x")
    built = tmp_path / "new.so"
    built.write_bytes(b"y")
    monkeypatch.setattr(_aot, "_LOADED", {})
    target = _aot.install(built)
    assert target == _aot.path() and target.read_bytes() == b"y" and not built.exists()
    assert not older.exists() and other_cpu.exists() and other_python.exists()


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


def test_a_worker_that_cannot_be_forked_has_its_lanes_run_here(monkeypatch):
    def no_fork():
        raise BlockingIOError(11, "Resource temporarily unavailable")  # a process limit (EAGAIN)

    monkeypatch.setattr(os, "fork", no_fork)
    out = _forked.shared_empty(100, np.int64)
    _forked.run_lanes(_fill, 3, (out, -1))
    assert out.tolist() == [i * i for i in range(100)]


def test_workers_reaped_by_someone_else_still_count():
    # SIGCHLD ignored: the kernel reaps the workers itself and waitpid fails (ECHILD); their flags say they finished
    code = ("import signal, numpy as np; signal.signal(signal.SIGCHLD, signal.SIG_IGN)\n"
            "from jnd import _forked\n"
            "calls = []\n"
            "def fill(w, n, out):\n"
            "    for i in range(w, out.size, n): out[i] = i * i\n"
            "out = _forked.shared_empty(1000, np.int64)\n"
            "_forked.run_lanes(fill, 2, (out,), reset=lambda: calls.append(1))\n"
            "print(int((out == np.arange(1000) ** 2).all()), len(calls))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.stdout.split() == ["1", "0"], res.stderr[-2000:]  # all items, and no recomputation


SIGNAL_CHILD = r"""
import os, signal, sys, numpy as np
from jnd import _forked
# set either way: a process started with SIGINT ignored (as pytest-xdist's workers start theirs) keeps it ignored
signal.signal(signal.SIGINT, signal.SIG_IGN if sys.argv[1] == "ignore" else signal.default_int_handler)
resets = []
def lanes(w, n, out):
    if w == 1:
        os.kill(os.getpid(), signal.SIGINT)  # a Ctrl-C reaching the worker
    for i in range(w, out.size, n):
        out[i] = i + 1
out = _forked.shared_empty(100, np.int64)
try:
    _forked.run_lanes(lanes, 2, (out,), reset=lambda: resets.append(1))
except KeyboardInterrupt:
    print("interrupted")
print(int((out == np.arange(1, 101)).all()), len(resets))
"""


@pytest.mark.parametrize("parent,expected", [("ignore", ["1", "0"]), ("default", ["1", "1"])])
def test_a_worker_follows_its_parents_ctrl_c(parent, expected):
    # ignored by the parent: the worker carries on; Python's handler: the worker dies at once, and the parent
    # (which did not get the signal itself) computes everything again
    res = subprocess.run([sys.executable, "-c", SIGNAL_CHILD, parent], capture_output=True, text=True, timeout=120)
    assert res.stdout.split() == expected, res.stderr[-2000:]


ORPHAN_CHILD = r"""
import os, sys, time, numpy as np
from jnd import _forked
pids = _forked.shared_empty(2, np.int64)
def lanes(w, n, pids):
    if w == 1:
        pids[1] = os.getpid()
        time.sleep(60)
    else:
        while pids[1] == 0:
            time.sleep(0.01)
        print(int(pids[1]), flush=True)
        time.sleep(60)
_forked.run_lanes(lanes, 2, (pids,))
"""


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie waiting for whoever adopted it to reap it."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


def test_a_worker_dies_with_its_parent():
    with subprocess.Popen([sys.executable, "-c", ORPHAN_CHILD], stdout=subprocess.PIPE, text=True) as proc:
        try:
            worker = int(proc.stdout.readline())
            assert _running(worker)
            proc.kill()  # SIGKILL: no handler, no finally in the parent
            proc.wait(timeout=30)
            deadline = time.monotonic() + 10
            while _running(worker) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert not _running(worker)
        finally:
            proc.kill()
