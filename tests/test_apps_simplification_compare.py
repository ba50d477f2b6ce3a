"""``jndlab simplify --compare`` (paper Fig. 16): the JND stop, 5 % beyond it, and the quadric baseline."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from jnd.mesh import load_mesh
from jnd.simplification import SimplifyOptions, flipped_faces, manifold_report, simplify

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def spot(mesh_path):
    return load_mesh(mesh_path("spot.obj"))


@pytest.fixture(scope="module")
def comparison(spot):
    from experiments.simplification_compare import compare_simplifications

    return compare_simplifications(spot, options=SimplifyOptions(n_lights=8), mrms_samples=20_000)


def test_quadric_baseline_reaches_the_vertex_count(spot):
    from experiments.simplification_compare import quadric_baseline

    for n in (2500, 1000):
        q = quadric_baseline(spot, n)
        rep = manifold_report(q)
        # spot.obj is closed and of genus 0: a topology-preserving collapse keeps chi = 2, so F = 2 V - 4.
        assert q.n_vertices == n and q.n_faces == 2 * n - 4
        assert rep["valid_manifold"] and rep["euler_characteristic"] == 2
    # MeshLab's "preserve normal" keeps faces from turning over as they collapse (at a third of the vertices,
    # one face of the 1,996 sits closer to another part of the cow than to its own and counts as flipped)
    assert flipped_faces(quadric_baseline(spot, 2500), spot).sum() == 0


def test_the_three_meshes_and_their_sizes(spot, comparison):
    jnd, beyond, quadric = (comparison[k] for k in ("jnd", "jnd_plus_5pct", "quadric"))
    # (a) is the JND stop of a plain run with the same options
    plain = simplify(spot, options=SimplifyOptions(n_lights=8))
    assert comparison.jnd_result.stopped == "jnd" and jnd.mesh.n_vertices == plain.vertices_after
    np.testing.assert_array_equal(jnd.mesh.faces, plain.mesh.faces)
    # (b) 5 % of the input's 2,930 merged vertices more: 0.05 * 2930 = 146.5, rounded half up to 147
    assert comparison.jnd_result.vertices_before == 2930
    assert beyond.mesh.n_vertices == jnd.mesh.n_vertices - 147 and comparison.beyond_result.stopped == "target"
    assert comparison.beyond_result.max_cost > 0  # past the stop: visible collapses by definition (Eq. 15)
    # (c) the baseline at the size of (a)
    assert quadric.mesh.n_vertices == jnd.mesh.n_vertices
    for m in (jnd, beyond, quadric):
        assert m.valid_manifold and m.flipped_faces == 0


def test_scores_against_the_original(comparison):
    jnd, beyond, quadric = (comparison[k] for k in ("jnd", "jnd_plus_5pct", "quadric"))
    # The JND stop is below the visibility threshold on average (S < 1, paper §6.2 Eq. 19); going on past the
    # stop moves the surface further from the original, in S and in MRMS (Fig. 16 (b) against (a)).
    assert 0 < jnd.score < 1
    assert beyond.score > jnd.score and beyond.mrms > jnd.mrms
    for m in (jnd, beyond, quadric):
        assert m.mrms > 0 and 0 < m.mrms_stderr < m.mrms
        assert 0 <= m.above_jnd < 1 and m.ratio_p99 > 0
    # each figure is that of the mesh against the input, computed with the run's settings (8 lights, 20,000 samples,
    # seed 0): jnd.simplification.simplification_score and jnd.mrms.mrms called here directly
    from jnd.mrms import mrms
    from jnd.profiler import Profiler
    from jnd.simplification import simplification_score

    prof = Profiler(comparison.original)
    for m in (jnd, beyond, quadric):
        direct = simplification_score(prof, m.mesh, light="independent", n_lights=8)
        assert m.score == direct.score
        assert m.mrms == mrms(comparison.original, m.mesh, n_samples=20_000, seed=0).mrms
    s = comparison.summary()
    assert s["schema_version"] == 1 and set(s["meshes"]) == {"jnd", "jnd_plus_5pct", "quadric"}
    assert s["meshes"]["quadric"]["score"] == quadric.score
    json.dumps(s)  # serialisable as it is


def test_figure_shows_four_panels(comparison):
    from experiments.simplification_compare import render_figure

    from experiments.simplification_compare import figure_camera

    png = render_figure(comparison, panel_px=(160, 180))
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    # four panels cropped alike to the original's projection (3 % margin = 5.4 px of the 180) and 80 px of
    # captions above them
    camera = figure_camera(comparison.camera, (160, 180))
    px, _ = camera.project_px(comparison.original.vertices)
    cw = int(np.ceil(px[:, 0].max() + 5.4)) - int(np.floor(px[:, 0].min() - 5.4))
    ch = int(np.ceil(px[:, 1].max() + 5.4)) - int(np.floor(px[:, 1].min() - 5.4))
    assert img.shape == (ch + 80, 4 * cw, 3) and 0 < cw <= 160 and 0 < ch <= 180
    panels = [img[80:, i * cw:(i + 1) * cw] for i in range(4)]
    for p in panels:
        lit = (p.sum(axis=2) > 30).mean()
        assert 0.05 < lit < 0.95  # a shaded cow on a black background
    assert np.abs(panels[0] - panels[3]).max() > 0  # the baseline is not the original


def run(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=900, cwd=str(cwd))


def test_cli_compare_writes_meshes_figure_and_json(mesh_path, tmp_path):
    out = tmp_path / "out"
    proc = run("simplify", mesh_path("spot.obj"), "--compare", "-o", out, "--lights", "8", "--mrms-samples", "20000")
    assert proc.returncode == 0, proc.stderr
    names = ["spot_jnd.ply", "spot_jnd_plus_5pct.ply", "spot_quadric.ply", "spot_compare.png", "spot_compare.json"]
    assert sorted(p.name for p in out.iterdir()) == sorted(names)
    s = json.loads((out / "spot_compare.json").read_text())
    for label in ("jnd", "jnd_plus_5pct", "quadric"):
        entry = s["meshes"][label]
        assert {"score", "mrms", "vertices", "fraction_above_jnd"} <= set(entry)
        assert load_mesh(out / f"spot_{label}.ply").n_vertices == entry["vertices"]
    assert s["meshes"]["jnd"]["score"] < 1 and "S = " in proc.stdout
    assert (out / "spot_compare.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # nothing written is overwritten without --overwrite, and the check comes before any computing
    again = run("simplify", mesh_path("spot.obj"), "--compare", "-o", out, "--lights", "8")
    assert again.returncode == 2 and "already exists (pass --overwrite" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("extra, pattern", [
    (["--target-vertices", "100"], r"--target-vertices: not with --compare"),
    (["--mrms-samples", "5"], r"--mrms-samples '5': must be a whole number >= 100"),
])
def test_cli_compare_bad_options(mesh_path, tmp_path, extra, pattern):
    import re

    proc = run("simplify", mesh_path("spot.obj"), "--compare", "-o", tmp_path / "o", *extra)
    assert proc.returncode == 2 and re.search(pattern, proc.stderr), proc.stderr
    assert not (tmp_path / "o").exists()


def test_cli_compare_output_must_be_a_folder(mesh_path, tmp_path):
    f = tmp_path / "file.ply"
    f.write_text("x")
    proc = run("simplify", mesh_path("spot.obj"), "--compare", "-o", f)
    assert proc.returncode == 2 and "with --compare, -o names a folder" in proc.stderr
    assert f.read_text() == "x"
