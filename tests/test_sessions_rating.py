"""The rating (validation) runner: the 10-second rule on an injected clock, the order, the simulated rater, resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from analysis.log_format import column
from experiments.design import rating_schedule, rng_for
from experiments.logs import RATING_COLUMNS, LogError, columns_dict, read_rows, read_tsv
from experiments.observers import SimulatedRater
from experiments.protocol import load_protocol
from experiments.rating import RatingGate, orbit
from experiments.session import run_session
from jnd.display import Camera
from jnd.errors import JndlabError
from jnd.mesh import load_mesh
from session_files import crash_after

REPO = Path(__file__).resolve().parents[1]


def _normals(v, f):
    n = np.zeros_like(v)
    c = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    for k in range(3):
        np.add.at(n, f[:, k], c)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def _write_obj(path: Path, v, f) -> None:
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")


def make_validation(tmp_path: Path, cow: Path, *, min_interaction_s: float = 10.0, n_dummy: int = 2,
                    response_time_s: float = 3.0, lights: str = '["front"]', levels=(1, 2)) -> Path:
    """A small validation protocol: 3 references (cow and two rotated copies), each with noisy copies at 2 levels.

    The noise is the paper's Eq. 13 with a uniform magnitude along the vertex normal (random signs from a
    seeded generator): ``level * 0.001`` of the bounding-box diagonal.
    """
    mesh = load_mesh(cow)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    rng = np.random.default_rng(7)
    rows = ["reference\tstimulus\tnoise_method\tnoise_level\tdirection\tmrms"]
    for k, angle in enumerate((0.0, 90.0, 180.0)):
        a = np.deg2rad(angle)
        rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        ref = v @ rot.T
        _write_obj(tmp_path / f"ref{k}.obj", ref, f)
        diag = float(np.linalg.norm(ref.max(0) - ref.min(0)))
        n = _normals(ref, f)
        for level in levels:
            signs = rng.choice([-1.0, 1.0], size=(len(ref), 1))
            _write_obj(tmp_path / f"ref{k}-uniform-{level}.obj", ref + signs * level * 0.001 * diag * n, f)
            rows.append(f"ref{k}.obj\tref{k}-uniform-{level}.obj\tuniform\t{level}\tnormal\tn/a")
    (tmp_path / "list.tsv").write_text("\n".join(rows) + "\n")
    protocol = f"""\
schema_version = 1
kind = "validation"
task = "validation"

[display]
viewing_distance_cm = 50.0

[session]
sessions_per_participant = 2
n_dummy_trials = {n_dummy}
min_interaction_s = {min_interaction_s}
lights = {lights}
intertrial_s = 0.1

[stimuli]
list = "list.tsv"

[simulation]
response_time_s = {response_time_s}
viewport_px = [160, 180]
"""
    (tmp_path / "validation.toml").write_text(protocol)
    return tmp_path / "validation.toml"


def test_rating_gate_refuses_ratings_before_ten_seconds():
    clock = iter([100.0, 103.0, 109.999, 110.0]).__next__  # an injected clock: no real waiting
    gate = RatingGate(10.0, onset_s=clock())
    assert not gate.offer(4, t_s=clock()) and not gate.offer(4, t_s=clock())
    assert gate.offer(5, t_s=clock())
    assert (gate.rating, gate.n_early, gate.interaction_s) == (5, 2, 10.0)
    with pytest.raises(RuntimeError, match=r"already accepted"):
        gate.offer(1, t_s=200.0)
    with pytest.raises(ValueError, match=r"rating=6: must be a whole number from 0 to 5"):
        RatingGate(10.0, onset_s=0.0).offer(6, t_s=20.0)


def test_simulated_rater_rule():
    rater = SimulatedRater()
    assert rater.expected_rating(0.0) == 0.0
    assert rater.expected_rating(1.0) == pytest.approx(5 * (1 / 1.5**2) / (1 + 1 / 1.5**2))  # 1.54
    assert rater.expected_rating(2.0) == pytest.approx(3.2, abs=0.01)
    s = np.linspace(0, 10, 101)
    assert np.all(np.diff([rater.expected_rating(x) for x in s]) > 0)
    rng = np.random.default_rng(0)
    means = [np.mean([rater.rate(x, rng) for _ in range(400)]) for x in (0.2, 1.0, 2.0, 5.0)]
    assert np.all(np.diff(means) > 0) and all(0 <= m <= 5 for m in means)
    with pytest.raises(ValueError, match=r"score=-1.0: must be a finite JND score >= 0"):
        rater.expected_rating(-1.0)


def test_the_validation_protocols_order_never_repeats_a_reference():
    p = load_protocol(REPO / "protocols" / "validation.toml")
    for seed in range(200):
        for session in (1, 2):
            sched = rating_schedule(p.entries, p.session.lights_of(session), p.session.n_dummy_trials,
                                    rng=rng_for(f"{seed:064x}", 0, 0))
            refs = [p.entries[i].reference for i, _, _ in sched]
            assert all(a != b for a, b in zip(refs, refs[1:]))
            assert len(sched) == 65 and [d for _, _, d in sched[:6]] == [True] * 5 + [False]


@pytest.fixture(scope="module")
def validation(tmp_path_factory, mesh_path):
    folder = tmp_path_factory.mktemp("validation")
    protocol = make_validation(folder, mesh_path("cow.obj"))
    result = run_session(protocol, participant="r01", data_dir=folder / "data", observer="simulated")
    return protocol, result


def test_simulated_rating_session_enforces_the_ten_second_rule(validation):
    protocol, result = validation
    assert result.state == "completed" and result.n_logged == 2 + 6
    frame = read_tsv(result.tsv)
    document = json.loads(result.json.read_text())
    sidecar = document["jndlab"]
    for name in frame.columns:
        assert frame[name].dtype == {"int": np.int64, "float": np.float64, "str": object,
                                     "datetime": object}[column("rating", name).dtype], name
    assert {k: document[k] for k in columns_dict(RATING_COLUMNS)} == columns_dict(RATING_COLUMNS)
    assert document["TaskName"] == "validation" and document["TaskDescription"].startswith("Rating of noise")
    # The rater pressed at 3 s, then every second: 3..9 s refused, 10 s accepted.
    assert (frame["interaction_s"] >= 10.0).all() and (frame["interaction_s"] == 10.0).all()
    assert (frame["n_early_keys"] == 7).all()
    assert list(frame["dummy"]) == [1, 1] + [0] * 6
    refs = list(frame["reference"])
    assert all(a != b for a, b in zip(refs, refs[1:]))  # no two meshes of one reference in a row
    assert frame["rating"].between(0, 5).all() and (frame["light"] == "front").all()
    measured = frame[frame["dummy"] == 0]
    assert sorted(measured["stimulus"]) == sorted(f"ref{k}-uniform-{lv}.obj" for k in range(3) for lv in (1, 2))
    assert measured["mrms"].isna().all()
    # The JND score (Eq. 19) grows with the noise level, and the ratings with it.
    score = measured.groupby("noise_level")["jnd_score"].mean()
    assert 0 < score[1.0] < score[2.0]
    assert measured.groupby("noise_level")["rating"].mean()[2.0] >= measured.groupby("noise_level")["rating"].mean()[1.0]
    assert sidecar["state"] == "completed" and sidecar["lights"] == ["front"] and len(sidecar["stimuli"]) == 6
    assert sidecar["observer"]["role"] == "rater" and all(len(s["stimulus_sha256"]) == 64 for s in sidecar["stimuli"])


def test_rating_session_resumes_after_a_crash(validation, tmp_path):
    protocol, result = validation
    again = run_session(protocol, participant="r01", data_dir=tmp_path, observer="simulated")
    lines = again.tsv.read_bytes().split(b"\n")
    crash_after(again, 3, extra=lines[4][:10])  # 3 trials and a cut 4th
    resumed = run_session(protocol, participant="r01", data_dir=tmp_path, observer="simulated")
    assert resumed.resumed and resumed.n_run == 5 and resumed.state == "completed"
    drop = ("onset_utc", "response_utc")
    rows = lambda p: [{k: v for k, v in r.items() if k not in drop} for r in read_rows(p, RATING_COLUMNS).rows]  # noqa
    assert rows(resumed.tsv) == rows(result.tsv)
    assert (tmp_path / "sub-r01" / "ses-1" / "beh" / (resumed.tsv.name + ".truncated-1")).is_file()


def test_resume_refuses_a_mesh_that_changed_since_the_session_started(validation, tmp_path):
    """The sidecar holds every mesh's SHA-256; a noisy copy regenerated between a crash and the resume would have
    the logged and the coming trials rate different files (found by a review: the resume went through)."""
    protocol, _ = validation
    again = run_session(protocol, participant="r04", data_dir=tmp_path, observer="simulated")
    crash_after(again, 1)
    changed = protocol.parent / "ref0-uniform-1.obj"
    changed.write_text(changed.read_text() + "# regenerated\n")
    before = again.tsv.read_bytes(), again.json.read_bytes()
    with pytest.raises(LogError, match=r"_beh.json: .*ref0-uniform-1.obj changed since the session started "
                                       r"\(stimuli\[\d+\].stimulus_sha256='[0-9a-f]{64}' in the sidecar, '[0-9a-f]{64}' "
                                       r"now\): restore it, or pass --new-session"):
        run_session(protocol, participant="r04", data_dir=tmp_path, observer="simulated")
    assert (again.tsv.read_bytes(), again.json.read_bytes()) == before  # nothing written


def test_second_session_uses_the_other_light(mesh_path, tmp_path):
    protocol = make_validation(tmp_path, mesh_path("cow.obj"), lights='["front", "top-left"]', n_dummy=0, levels=(1,))
    r = run_session(protocol, participant="r02", session=2, data_dir=tmp_path / "d", observer="simulated")
    assert set(read_tsv(r.tsv)["light"]) == {"top-left"}


def test_a_missing_mesh_is_named_before_the_session_starts(mesh_path, tmp_path):
    protocol = make_validation(tmp_path, mesh_path("cow.obj"))
    (tmp_path / "ref1-uniform-2.obj").unlink()
    with pytest.raises(JndlabError, match=r"ref1-uniform-2.obj: no such mesh file \(stimulus list .*list.tsv, line 5; "
                                          r"`jndlab stimulus-set .*list.tsv -o .*list.tsv --overwrite` makes the noisy "
                                          r"meshes, `make validation-stimuli` those of protocols/validation.toml\)"):
        run_session(protocol, participant="r03", data_dir=tmp_path / "d", observer="simulated")
    assert not list((tmp_path / "d").glob("sub-r03/ses-1/beh/*.tsv"))


def test_a_pair_with_other_faces_is_refused_before_the_first_trial(mesh_path, tmp_path):
    """Found by a review: the check ran when the pair came up, so the session stopped mid-run after logging trials."""
    protocol = make_validation(tmp_path, mesh_path("cow.obj"))
    lines = (tmp_path / "ref2-uniform-2.obj").read_text().splitlines()
    (tmp_path / "ref2-uniform-2.obj").write_text("\n".join(lines[:-1]) + "\n")  # its last face dropped
    with pytest.raises(JndlabError, match=r"ref2-uniform-2.obj: must have the same vertices and faces as its reference "
                                          r".*ref2.obj \(noise moves vertices only\), stimulus list line 7"):
        run_session(protocol, participant="r05", data_dir=tmp_path / "d", observer="simulated")
    assert not (tmp_path / "d").exists()  # nothing written, no folder left


def test_orbit_keeps_the_distance_and_turns_the_view():
    cam = Camera(position=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), viewport_px=(100, 100))
    turned = orbit(cam, 90.0, 0.0)
    np.testing.assert_allclose(turned.position, (5.0, 0.0, 0.0), atol=1e-12)
    up = orbit(cam, 0.0, 30.0)
    assert up.distance == pytest.approx(5.0) and up.position[1] == pytest.approx(5 * np.sin(np.deg2rad(30)))
