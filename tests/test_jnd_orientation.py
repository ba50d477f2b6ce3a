"""Orientation on load: consistent winding, closed surfaces outward, the file's vertices untouched."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from jnd.mesh import Mesh, load_mesh
from jnd.orientation import orient
from jnd.profiler import Profiler

SHARED = ["buste.off", "bimba.off", "rocker-arm.obj", "stanford-bunny.obj", "horse.ply", "nefertiti.obj",
          "cow.obj", "spot.obj", "igea.ply"]


def _write_off(path, vertices, faces):
    lines = ["OFF", f"{len(vertices)} {len(faces)} 0"]
    lines += [" ".join(repr(float(x)) for x in v) for v in vertices]
    lines += ["3 " + " ".join(str(int(i)) for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def _lit_fraction(renderer, mesh):
    from jnd.display import Camera

    camera = Camera.framing(mesh.bounds(), viewport_px=renderer.size_px)
    renderer.draw(mesh, camera, "front")
    covered = renderer.read_face_ids().face >= 0
    lum = renderer.read_luminance()
    return float(np.mean(lum[covered] > 0)), int(covered.sum())


@pytest.fixture(scope="module")
def small_renderer(gl_context):
    from stimuli.render import Renderer

    r = Renderer(gl_context, (320, 240), dither=False, output_bits=None)
    yield r
    r.release()


@pytest.mark.parametrize("name", SHARED)
def test_every_shared_mesh_is_mostly_lit_under_the_front_light(small_renderer, mesh_path, name):
    # Front light = towards the camera: every face seen from the front has l . n > 0 (Eq. 1 > 0); only
    # silhouette faces seen edge-on can be dark.  A mesh wound inward shows (almost) only black.
    fraction, covered = _lit_fraction(small_renderer, load_mesh(mesh_path(name)))
    assert covered > 1000
    assert fraction > 0.9, f"{name}: only {fraction:.1%} of its {covered} covered pixels are lit"


def test_horse_is_wound_inward_in_its_file_and_reoriented(small_renderer, mesh_path):
    kept = load_mesh(mesh_path("horse.ply"), orient=False)
    oriented = load_mesh(mesh_path("horse.ply"))
    # trimesh agrees that the file is closed and wound inward (negative signed volume).
    t = trimesh.Trimesh(kept.vertices, kept.faces, process=False)
    assert t.is_watertight and t.volume < 0
    assert kept.orientation.kept_file_winding and kept.orientation.faces_to_flip == kept.n_faces
    assert oriented.orientation.reoriented and oriented.orientation.faces_flipped == oriented.n_faces
    assert oriented.orientation.inverted_components == 1
    np.testing.assert_array_equal(oriented.vertices, kept.vertices)  # results stay indexed like the file
    np.testing.assert_array_equal(oriented.faces, kept.faces[:, ::-1])
    assert trimesh.Trimesh(oriented.vertices, oriented.faces, process=False).volume == pytest.approx(-t.volume)
    lit_kept, _ = _lit_fraction(small_renderer, kept)
    assert lit_kept < 0.1  # what issue 13 saw: an almost black picture


@pytest.mark.parametrize("name", ["cow.obj", "horse.ply"])
def test_profile_of_an_inverted_copy_equals_the_original(tmp_path, mesh_path, name):
    original = load_mesh(mesh_path(name))
    inverted = _write_off(tmp_path / "inverted.off", original.vertices, original.faces[:, ::-1])
    copy = load_mesh(inverted)
    assert copy.orientation.faces_flipped == original.n_faces
    np.testing.assert_array_equal(copy.faces, original.faces)
    a = Profiler(original).thresholds(light="front")
    b = Profiler(copy).thresholds(light="front")
    np.testing.assert_array_equal(a.jnd, b.jnd)
    np.testing.assert_array_equal(a.flags, b.flags)


def test_randomly_flipped_faces_are_restored_as_trimesh_fix_normals_does(mesh_path, rng):
    cow = load_mesh(mesh_path("cow.obj"))
    assert cow.orientation.faces_flipped == 0  # the file is consistent and outward
    flip = rng.random(cow.n_faces) < 0.3
    faces = cow.faces.copy()
    faces[flip] = faces[flip][:, ::-1]
    fixed = orient(Mesh(cow.vertices, faces, "scrambled cow"))
    assert fixed.orientation.faces_flipped == int(flip.sum())
    assert fixed.orientation.rewound_components == 1 and fixed.orientation.inverted_components == 0
    np.testing.assert_array_equal(fixed.faces, cow.faces)
    # The reference: trimesh's own repair (networkx traversal) on the same scrambled faces.
    t = trimesh.Trimesh(cow.vertices, faces, process=False)
    trimesh.repair.fix_normals(t, multibody=True)
    same_winding = [set(zip(f, np.roll(f, -1))) == set(zip(g, np.roll(g, -1))) for f, g in zip(t.faces, fixed.faces)]
    assert all(same_winding)


def test_open_mesh_keeps_the_majority_winding(mesh_path, rng):
    bunny = load_mesh(mesh_path("stanford-bunny.obj"))  # open: holes, 223 boundary edges
    assert bunny.orientation.closed_components == 0
    flip = rng.random(bunny.n_faces) < 0.2
    faces = bunny.faces.copy()
    faces[flip] = faces[flip][:, ::-1]
    fixed = orient(Mesh(bunny.vertices, faces, "scrambled bunny"))
    np.testing.assert_array_equal(fixed.faces, bunny.faces)
    # All faces inverted: an open surface has no inside, so it is consistent and left as it is.
    inverted = orient(Mesh(bunny.vertices, bunny.faces[:, ::-1], "inverted bunny"))
    assert inverted.orientation.faces_flipped == 0


def test_each_closed_body_is_turned_outward_on_its_own():
    # Two tetrahedra, the second wound inward, plus a Möbius strip (non-orientable: left as it is).
    tet_v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    tet_f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])  # outward
    n = 8  # Möbius strip: a band of 2n vertices whose ends are joined with a half twist
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    mob = []
    for s in (-0.3, 0.3):
        mob.append(np.stack([(1 + s * np.cos(t / 2)) * np.cos(t), (1 + s * np.cos(t / 2)) * np.sin(t),
                             s * np.sin(t / 2)], axis=1))
    mob_v = np.concatenate(mob) + [10, 0, 0]
    mob_f = []
    for i in range(n):
        j = (i + 1) % n
        a, b, c, d = i, j, n + i, n + j
        if j == 0:  # the twist: the inner edge meets the outer one
            b, d = n + j, j
        mob_f += [[a, b, d], [a, d, c]]
    v = np.concatenate([tet_v, tet_v + 5, mob_v])
    f = np.concatenate([tet_f, tet_f[:, ::-1] + 4, np.array(mob_f) + 8])
    m = orient(Mesh(v, f, "bodies"))
    o = m.orientation
    assert (o.components, o.closed_components, o.inverted_components, o.nonorientable_components) == (3, 2, 1, 1)
    assert o.faces_flipped == 4
    np.testing.assert_array_equal(m.faces[:8], np.concatenate([tet_f, tet_f + 4]))
    np.testing.assert_array_equal(m.faces[8:], f[8:])
    assert "non-orientable" in o.describe()


def _jndlab(*args):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=600)


def test_profile_json_reports_the_reorientation(tmp_path, mesh_path):
    res = _jndlab("profile", mesh_path("horse.ply"), "-o", tmp_path / "h.npy", "--json")
    assert res.returncode == 0, res.stderr
    orientation = json.loads(res.stdout)["orientation"]
    # 96,966: every face of horse.ply (../shared/meshes/README.md: one closed component wound inward)
    assert load_mesh(mesh_path("horse.ply"), orient=False).n_faces == 96966
    assert orientation["reoriented"] is True and orientation["faces_flipped"] == 96966
    assert orientation["inverted_components"] == 1
    res = _jndlab("profile", mesh_path("horse.ply"), "-o", tmp_path / "k.npy", "--json", "--keep-orientation")
    kept = json.loads(res.stdout)["orientation"]
    assert kept["reoriented"] is False and kept["kept_file_winding"] and kept["faces_to_flip"] == 96966
    # The profile under the front light differs: the file's winding puts the light behind the faces.
    assert not np.array_equal(np.load(tmp_path / "h.npy"), np.load(tmp_path / "k.npy"))
    res = _jndlab("render", mesh_path("horse.ply"), "-o", tmp_path / "h.png", "--width", "64", "--height", "48")
    assert res.returncode == 0 and "reoriented: 96966 faces flipped" in res.stdout
