"""jnd._threads.concurrently: the set-up's independent array pipelines at once, with the results of each alone."""

import threading

import numpy as np
import pytest

from jnd._threads import concurrently
from jnd.directions import vertex_frames
from jnd.mesh import load_mesh
from jnd.profiler import Profiler


def test_results_come_back_in_the_order_of_the_calls():
    seen = []

    def call(i):
        def run():
            seen.append(threading.get_ident())
            return np.arange(i + 1).sum()
        return run

    assert concurrently(*(call(i) for i in range(4))) == [0, 1, 3, 6]
    assert len(seen) == 4
    assert threading.get_ident() in seen  # the first call runs in the caller's thread


def test_the_first_exception_in_call_order_is_raised_after_every_call_has_ended():
    ended = []

    def slow_ok():
        np.sort(np.random.default_rng(0).random(200_000))
        ended.append("slow")
        return 1

    def fails(msg):
        def run():
            raise ValueError(msg)
        return run

    with pytest.raises(ValueError, match="first"):
        concurrently(slow_ok, fails("first"), fails("second"))
    assert ended == ["slow"]


def test_one_call_or_none_runs_here():
    assert concurrently() == []
    assert concurrently(lambda: threading.get_ident()) == [threading.get_ident()]


def test_the_profilers_set_up_at_once_equals_each_pipeline_alone(mesh_path):
    # bit for bit: threads change when each numpy loop runs, not its arithmetic
    prof = Profiler(load_mesh(mesh_path("horse.ply")))
    topo = prof.topology
    na, nb = topo.pair_normals()
    assert np.array_equal(prof._na0, na) and np.array_equal(prof._nb0, nb)
    sens0, behind = prof._initial_sensitivities()
    assert np.array_equal(prof._sens0, sens0) and np.array_equal(prof.behind_camera, behind)
    for got, alone in zip((prof._normals, prof._t1, prof._t2), vertex_frames(topo)):
        assert np.array_equal(got, alone)


ONE_CORE = r"""
import sys, numpy as np
from jnd._forked import worker_count
from jnd.mesh import load_mesh
assert worker_count() == 1
mesh = load_mesh(sys.argv[1])
np.save(sys.argv[2], mesh.faces)
print(mesh.orientation.faces_flipped, mesh.orientation.inverted_components)
"""


@pytest.mark.parametrize("name", ["horse.ply", "stanford-bunny.obj"])  # closed and wound inward; open
def test_orientation_on_one_core_flips_the_same_faces(mesh_path, tmp_path, name):
    # one core: the signed volumes are computed only once a closed component needs them, after the parity classes
    import os
    import subprocess
    import sys

    out = tmp_path / "faces.npy"
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    run = subprocess.run([sys.executable, "-c", ONE_CORE, str(mesh_path(name)), str(out)], env=env,
                         capture_output=True, text=True, check=True)
    here = load_mesh(mesh_path(name))
    assert run.stdout.split() == [str(here.orientation.faces_flipped), str(here.orientation.inverted_components)]
    assert np.array_equal(np.load(out), here.faces)
