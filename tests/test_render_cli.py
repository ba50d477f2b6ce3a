"""``jndlab render``: pictures, the JSON that reproduces a pixel, colouring by values, one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from experiments.cli import main
from experiments.cli.render import COLOURBAR_PX
from jnd.mesh import read_vertex_property
from experiments.outputs import write_values
from jnd.mesh import load_mesh
from stimuli import geometry as geo


def _run(capsys, *argv):
    code = main(["render", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def test_render_writes_the_picture_and_json_reproduces_a_pixel(capsys, tmp_path, mesh_path):
    mesh_file = mesh_path("cow.obj")
    out = tmp_path / "cow.png"
    code, stdout, err = _run(capsys, mesh_file, "-o", out, "--width", 400, "--height", 300, "--light", "top-left",
                             "--gamma", 1, "--no-dither", "--json")
    assert code == 0, err
    image = np.asarray(Image.open(out))
    assert image.shape == (300, 400, 3)
    info = json.loads(stdout)
    assert info["viewport_px"] == [0, 0, 400, 300] and info["light"] == "top-left"
    view, proj = np.array(info["view_matrix"]), np.array(info["projection_matrix"])
    light = np.array(info["light_model"])
    # Reproduce pixels: project face centroids with the printed matrices, compare with Eq. (1).
    mesh = load_mesh(mesh_file)
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    clip = np.c_[centroids, np.ones(len(centroids))] @ (proj @ view).T
    ndc = clip[:, :3] / clip[:, 3:]
    x = (ndc[:, 0] + 1) / 2 * 400
    y = (ndc[:, 1] + 1) / 2 * 300
    normals = geo.face_normals(mesh.vertices, mesh.faces)
    lum = np.maximum(normals @ light, 0.0)
    facing = np.sum(normals * (np.array(info["camera"]["position"]) - centroids), axis=1) > 0
    rows, cols = (300 - 1 - np.floor(y)).astype(int), np.floor(x).astype(int)
    inside = (rows >= 0) & (rows < 300) & (cols >= 0) & (cols < 400) & facing
    got = image[rows[inside], cols[inside], 0] / 255.0
    match = np.abs(got - lum[inside]) <= 1.0 / 255.0
    assert match.mean() > 0.6  # the rest: occluded centroids or pixels shared with a neighbour face
    assert info["camera"]["fov_deg"] == 60.0 and info["transfer"] == {"kind": "gamma", "gamma": 1.0}


def test_render_coloured_by_a_jnd_profile_ply(capsys, tmp_path, mesh_path):
    mesh = load_mesh(mesh_path("cow.obj"))
    values = mesh.vertices[:, 1] - mesh.vertices[:, 1].min()
    ply = write_values(tmp_path / "cow_jnd.ply", mesh, {"jnd": values, "jnd_flags": np.zeros(mesh.n_vertices, np.int32)})
    assert np.allclose(read_vertex_property(ply, "jnd"), values.astype(np.float32))
    out = tmp_path / "cow_jnd.png"
    code, stdout, err = _run(capsys, mesh_path("cow.obj"), "-o", out, "--values", ply, "--width", 320, "--height", 240,
                             "--colormap", "magma")
    assert code == 0, err
    image = np.asarray(Image.open(out).convert("RGB"))
    assert image.shape == (240, 320 + COLOURBAR_PX, 3)
    assert "colour bar" in stdout
    # The bar itself: a column of the colour map, dark at the bottom and bright at the top.
    bar = image[:, 320 + int(0.27 * COLOURBAR_PX), :].astype(int)
    assert bar[int(0.15 * 240)].sum() > bar[int(0.85 * 240)].sum() + 200
    # Coloured, not grey: magma's red channel leads on the mesh.
    mesh_part = image[:, :320].astype(int)
    lit = mesh_part.sum(axis=2) > 60
    assert lit.any() and np.mean(mesh_part[lit, 0] > mesh_part[lit, 2]) > 0.5


def test_ascii_ply_values_and_ranges(tmp_path, capsys, mesh_path):
    mesh = load_mesh(mesh_path("cow.obj"))
    path = tmp_path / "values.ply"
    lines = ["ply", "format ascii 1.0", f"element vertex {mesh.n_vertices}", "property float x", "property float y",
             "property float z", "property float roughness", "end_header"]
    lines += [f"{x} {y} {z} {i * 0.5}" for i, (x, y, z) in enumerate(mesh.vertices)]
    path.write_text("\n".join(lines) + "\n")
    assert read_vertex_property(path, "roughness")[3] == 1.5
    code, _, err = _run(capsys, mesh_path("cow.obj"), "-o", tmp_path / "r.png", "--values", path, "--property",
                        "roughness", "--range", "0,100", "--width", 64, "--height", 48)
    assert code == 0, err
    # the range is the colour map's: another range gives another picture of the mesh (the bar's labels aside)
    code, _, err = _run(capsys, mesh_path("cow.obj"), "-o", tmp_path / "r2.png", "--values", path, "--property",
                        "roughness", "--range", "0,2000", "--width", 64, "--height", 48)
    assert code == 0, err
    a = np.asarray(Image.open(tmp_path / "r.png").convert("RGB"))[:, :64].astype(int)
    b = np.asarray(Image.open(tmp_path / "r2.png").convert("RGB"))[:, :64].astype(int)
    lit = a.sum(axis=2) > 0
    assert lit.any() and np.mean(np.any(a[lit] != b[lit], axis=1)) > 0.5


def test_calibration_file_changes_the_picture(capsys, tmp_path, mesh_path):
    cal = tmp_path / "display.json"
    cal.write_text(json.dumps({"schema_version": 1, "format": "jndlab-display-calibration", "bits": 8,
                               "codes": [0, 128, 255], "luminance_cd_m2": [1.0, 10.0, 100.0]}))
    args = (mesh_path("cow.obj"), "--width", 160, "--height", 120, "--no-dither")
    assert _run(capsys, *args, "-o", tmp_path / "g.png")[0] == 0
    code, stdout, err = _run(capsys, *args, "-o", tmp_path / "c.png", "--calibration", cal, "--json")
    assert code == 0, err
    assert json.loads(stdout)["transfer"]["format"] == "jndlab-display-calibration"
    g = np.asarray(Image.open(tmp_path / "g.png")).astype(int)
    c = np.asarray(Image.open(tmp_path / "c.png")).astype(int)
    assert np.any(g != c)
    assert json.loads(stdout)["transfer"]["codes"] == [0, 128, 255]
    # The picture is the calibration's: the same scene drawn by a Renderer with Calibration.from_json of the file,
    # the command's camera (framing at 60 deg), front light, no dither and no ambient.
    from jnd.display import Camera
    from jnd.lighting import resolve_light
    from stimuli.render import Renderer
    from stimuli.transfer import Calibration

    cow = load_mesh(mesh_path("cow.obj"))
    camera = Camera.framing(cow.bounds(), fov_deg=60.0, viewport_px=(160, 120))
    renderer = Renderer.offscreen((160, 120), transfer=Calibration.from_json(cal.read_text()), dither=False)
    try:
        renderer.draw(cow, camera, resolve_light("front", camera))
        expected = renderer.read_image()
    finally:
        renderer.release()
    np.testing.assert_array_equal(c[:, :, :3], expected)


@pytest.mark.parametrize("extra, match", [
    (["--light", "independent"], "needs one light"),
    (["--range", "3,1", "--values", "VALUES"], "LO must be below HI"),
    (["--range", "a", "--values", "VALUES"], "expected two numbers"),
    (["--colormap", "nope", "--values", "VALUES"], "not a matplotlib colour map"),
    (["--values", "VALUES", "--property", "curvature"], "no vertex property 'curvature' .*jnd"),
    (["--samples", "3"], "samples=3"),
    # the colouring options without --values: refused, not ignored (found by a review)
    (["--property", "curvature"], r"--property curvature: only applies with --values FILE.ply"),
    (["--colormap", "magma"], r"--colormap magma: only applies with --values FILE.ply"),
    (["--range", "0,1"], r"--range 0,1: only applies with --values FILE.ply"),
    (["--ambient", "1.5"], "ambient=1.5"),
    # llvmpipe's largest framebuffer is 16384 px a side (GL_MAX_RENDERBUFFER_SIZE): the size is what to change
    (["--width", "100000", "--height", "100000"], r"--width 100000 --height 100000: cannot create an offscreen OpenGL "
                                                  r"context \(EGL\) of that size"),
    (["--values", "NAN_VALUES"], r"nan.ply: property 'jnd': 1 vertices used by faces have NaN or infinite values"),
    (["--calibration", "MISSING.json"], "MISSING.json: no such file"),
])
def test_bad_options_are_one_line_errors(capsys, tmp_path, mesh_path, extra, match):
    mesh = load_mesh(mesh_path("cow.obj"))
    ply = write_values(tmp_path / "v.ply", mesh, {"jnd": np.ones(mesh.n_vertices)})
    nan = write_values(tmp_path / "nan.ply", mesh, {"jnd": np.where(np.arange(mesh.n_vertices) == 5, np.nan, 1.0)})
    extra = [str(ply) if e == "VALUES" else str(nan) if e == "NAN_VALUES" else str(tmp_path / e) if e.endswith(".json")
             else e for e in extra]
    code = main(["render", str(mesh_path("cow.obj")), "-o", str(tmp_path / "x.png"), "--width", "32", "--height", "32",
                 *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("jndlab render: error: ") and err.count("\n") == 1
    import re

    assert re.search(match, err), err


def test_bad_light_is_an_argparse_error(capsys, tmp_path, mesh_path):
    with pytest.raises(SystemExit) as exit_info:
        main(["render", str(mesh_path("cow.obj")), "-o", str(tmp_path / "x.png"), "--light", "sideways"])
    assert exit_info.value.code == 2
    assert "error: argument --light: light='sideways'" in capsys.readouterr().err.splitlines()[-1]


def test_bad_files_are_one_line_errors(capsys, tmp_path, mesh_path):
    missing = tmp_path / "nope.obj"
    code, _, err = _run(capsys, missing, "-o", tmp_path / "a.png")
    assert code == 2 and "no such mesh file" in err and err.count("\n") == 1
    code, _, err = _run(capsys, mesh_path("cow.obj"), "-o", tmp_path / "a.jpg")
    assert code == 2 and "expected a .png output" in err
    other = load_mesh(mesh_path("spot.obj"))
    ply = write_values(tmp_path / "spot.ply", other, {"jnd": np.ones(other.n_vertices)})
    code, _, err = _run(capsys, mesh_path("cow.obj"), "-o", tmp_path / "a.png", "--values", ply)
    assert code == 2 and "vertices, but" in err
    (tmp_path / "bad.ply").write_bytes(b"not a ply")
    code, _, err = _run(capsys, mesh_path("cow.obj"), "-o", tmp_path / "a.png", "--values", tmp_path / "bad.ply")
    assert code == 2 and "not a PLY file" in err
    (tmp_path / "exists.png").write_bytes(b"")
    code, _, err = _run(capsys, mesh_path("cow.obj"), "-o", tmp_path / "exists.png")
    assert code == 2 and "already exists" in err
    (tmp_path / "cal.json").write_text("{}")
    code, _, err = _run(capsys, mesh_path("cow.obj"), "-o", tmp_path / "b.png", "--calibration", tmp_path / "cal.json")
    assert code == 2 and "schema_version=None" in err
