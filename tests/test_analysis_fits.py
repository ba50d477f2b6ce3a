"""Analysis on its own: log checks, QUEST replay, the three fits, params.toml and plots.

The logs here are written by ``tests/sim_logs.py`` (quest + a simulated observer, no renderer);
parameter recovery through the real session runner is in ``test_analysis_recovery.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from PIL import Image

from analysis.csf_fit import fit_csf
from analysis.fit import FitOptions, fit_folder
from analysis.logs import LogError, read_folder, read_log
from analysis.masking_fit import fit_masking
from analysis.slope_fit import fit_slope
from analysis.thresholds import session_thresholds
from jnd.params import load_params
from jnd.perception import CSF, Masking, PerceptualModel
from quest import Quest

from sim_logs import write_panel, write_session


def jndlab(*args):
    return subprocess.run([sys.executable, "-m", "experiments.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def panel(tmp_path_factory):
    root = tmp_path_factory.mktemp("panel")
    write_panel(root, PerceptualModel(), np.random.default_rng(7), participants=3, sessions=2,
                mask_factors=tuple(np.geomspace(0.6, 4, 7)))
    return root


# ----------------------------------------------------------------------------- fits on exact data


def test_csf_fit_recovers_exact_parameters():
    truth = CSF(a=-10.0, f0=0.02, p=0.7)
    f = np.array([1.12, 2, 2.83, 4, 5.66, 8, 11.3, 16])
    fit = fit_csf(f, np.log10(truth(f)))
    np.testing.assert_allclose(fit.csf(f), truth(f), rtol=1e-6)
    assert (fit.csf.a, fit.csf.f0, fit.csf.p) == pytest.approx((-10.0, 0.02, 0.7), rel=1e-6)  # the parameters too
    assert fit.rms_residual < 1e-6


def test_fewer_than_three_csf_frequencies_are_refused_naming_them(tmp_path, monkeypatch):
    """A session aborted after two conditions: the message says which frequencies have thresholds (it named the
    internal function fit_csf, found by a review)."""
    import sim_logs

    monkeypatch.setattr(sim_logs, "FREQS", (2.0, 4.0))
    write_session(tmp_path, "p01", 1, "csf", PerceptualModel(), np.random.default_rng(0), trials=6)
    with pytest.raises(LogError, match=r"^only 2 CSF frequencies have a threshold \(2, 4 cpd\): the CSF's three "
                                       r"parameters need at least 3 \(complete more CSF conditions\)$"):
        fit_folder(tmp_path, FitOptions(n_boot=0))


def test_masking_fit_recovers_the_curve_and_reports_the_gain():
    truth = Masking(k1=0.01, k2=50.0, s=0.9, b=3.0)  # gain = 0.01 * 50**0.9 = 0.3381
    c = np.geomspace(0.6, 4.0, 7)
    fit = fit_masking(c, np.log10(truth(c)))
    np.testing.assert_allclose(fit.masking(c), truth(c), rtol=1e-6)
    assert fit.gain == pytest.approx(0.01 * 50**0.9, rel=1e-4)
    assert fit.masking.k2 == 88.29  # the degeneracy is resolved by fixing k2 (documented)


def test_a_nan_standard_error_is_floored_in_both_fits_not_a_scipy_error():
    """Issue 15: one NaN SE made fit_masking fail inside scipy ("Residuals are not finite").

    Both fits floor it to SE_FLOOR, so the fit equals the one with that SE set to SE_FLOOR
    (its weight 1 / SE_FLOOR = 100, the largest a point can get).
    """
    from analysis.csf_fit import SE_FLOOR, weights

    rng = np.random.default_rng(3)
    c = np.geomspace(0.6, 4.0, 7)
    y = np.log10(Masking()(c)) + rng.normal(0, 0.03, c.size)
    se = np.full(c.size, 0.05)
    se_nan, se_floor = se.copy(), se.copy()
    se_nan[2], se_floor[2] = np.nan, SE_FLOOR
    a, b = fit_masking(c, y, se_nan), fit_masking(c, y, se_floor)
    assert np.isfinite(a.gain) and a.gain == b.gain and a.masking.b == b.masking.b
    f = np.array([1.12, 2, 2.83, 4, 5.66, 8, 11.3, 16])
    ys = np.log10(CSF()(f)) + rng.normal(0, 0.03, f.size)
    se8 = np.full(f.size, 0.05)
    se8_nan, se8_floor = se8.copy(), se8.copy()
    se8_nan[5], se8_floor[5] = np.nan, SE_FLOOR
    assert fit_csf(f, ys, se8_nan).csf == fit_csf(f, ys, se8_floor).csf
    assert weights(se_nan, c.size)[2] == 1.0 / SE_FLOOR
    # an infinite SE carries no information: weight 0, the same fit as without the point (a review found it given
    # the largest weight)
    se8_inf = se8.copy()
    se8_inf[5] = np.inf
    assert weights(se8_inf, f.size)[5] == 0.0
    keep = np.arange(f.size) != 5
    np.testing.assert_allclose(fit_csf(f, ys, se8_inf).csf(f), fit_csf(f[keep], ys[keep], se8[keep]).csf(f), rtol=1e-6)
    with pytest.raises(ValueError, match="se: all 8 standard errors are infinite; there is nothing to fit"):
        weights(np.full(8, np.inf), 8)
    with pytest.raises(ValueError, match="se: expected 7 standard errors"):
        fit_masking(c, y, se[:3])


def test_slope_fit_on_fixed_design_recovers_beta(rng):
    # Method of constant stimuli around known thresholds: ML is near-unbiased there.
    t = rng.normal(-1.5, 0.2, 30)
    x = np.repeat(t, 200) + np.tile(np.linspace(-0.4, 0.4, 200), 30)
    g = np.repeat(np.arange(30), 200)
    u = 10 ** (3.0 * (x - t[g]))
    p = 0.05 + (1 - 0.05 - 0.02) * (1 - np.exp(-u))
    r = (rng.random(x.size) < p).astype(int)
    fit = fit_slope(x, r, g, gamma=0.05, lapse=0.02)
    assert fit.beta == pytest.approx(3.0, rel=0.08)
    assert fit.beta_ci[0] < 3.0 < fit.beta_ci[1]
    # threshold SE with 200 trials over +-0.4 log10 at beta 3 is ~0.02: no error above 5 SE, mean below 1.5 SE
    assert np.max(np.abs(fit.thresholds - t)) < 0.1 and np.mean(np.abs(fit.thresholds - t)) < 0.03


# ----------------------------------------------------------------------------- thresholds from the trials


def test_thresholds_are_replayed_from_trials_not_copied(panel):
    log = read_log(sorted(panel.glob("sub-p01/ses-1/beh/*task-csf_beh.tsv"))[0])
    table = session_thresholds(log)
    cond = log.sidecar["conditions"][3]
    trials = log.trials[log.trials["condition"] == cond["id"]]
    q = log.sidecar["quest"]
    quest = Quest.replay(list(zip(trials["intensity_used"], trials["response"].astype(int))), cond["t_guess"],
                         q["t_guess_sd"], p_threshold=q["p_threshold"], beta=q["beta"], delta=q["delta"],
                         gamma=q["gamma"], grain=q["grain"], range=q["range"])
    row = table[table["condition"] == cond["id"]].iloc[0]
    # log10 T of Eq. 11 = QUEST's threshold minus its x_threshold (module docstring of analysis.thresholds)
    assert row["log10_threshold"] == pytest.approx(quest.mean() - quest.x_threshold, abs=1e-12)
    assert row["n_trials"] == 20
    assert table["dummy"].sum() == 1  # the dummy frequency is kept, marked


def test_fit_on_a_small_panel_is_close_and_writes_params(panel, tmp_path):
    out = tmp_path / "params.toml"
    res = jndlab("fit", panel, "-o", out, "--plots", tmp_path / "plots", "--bootstrap", "20", "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    model = load_params(out)  # the JND model reads what the analysis writes
    f = np.array([1.12, 2, 2.83, 4, 5.66, 8, 11.3, 16])
    assert np.all(np.abs(model.csf(f) / CSF()(f) - 1) < 0.15)  # 3 observers x 2 sessions: a loose check
    prov = tomllib.loads(out.read_text())["provenance"]
    assert prov["n_sessions_csf"] == 6 and prov["n_dummy_staircases_excluded"] == 12
    assert len(prov["files"]) == 12 and prov["ci95"]["csf_peak_cpd"][0] < prov["ci95"]["csf_peak_cpd"][1]
    assert summary["psychometric"]["beta"] == pytest.approx(model.psychometric.beta)
    for name in ("fig5_csf", "fig7_masking", "psychometric"):
        for ext in ("png", "pdf"):
            path = tmp_path / "plots" / f"{name}.{ext}"
            assert path.stat().st_size > 10_000, path
        img = np.asarray(Image.open(tmp_path / "plots" / f"{name}.png").convert("L"), dtype=float)
        assert img.shape[0] > 400 and img.std() > 20  # not blank: lines, markers and text
    # refuses to overwrite
    again = jndlab("fit", panel, "-o", out, "--bootstrap", "0")
    assert again.returncode == 2 and "already exists" in again.stderr


def test_fitted_params_with_a_higher_csf_peak_lower_the_jnd(tmp_path, mesh_path):
    # Two panels with different true CSFs -> two params.toml -> jndlab profile --params: the more
    # sensitive observers (CSF twice as high) get the smaller JND.
    paths = {}
    for name, model in (("paper", PerceptualModel()),
                        ("sensitive", PerceptualModel(csf=CSF(a=-2 * 15.13 - 1, f0=0.0048, p=0.64)))):
        root = tmp_path / name
        write_panel(root, model, np.random.default_rng(1), participants=2, sessions=2)
        paths[name] = tmp_path / f"{name}.toml"
        res = jndlab("fit", root, "-o", paths[name], "--bootstrap", "0")
        assert res.returncode == 0, res.stderr
    fitted = {k: load_params(v) for k, v in paths.items()}
    assert fitted["sensitive"].csf(fitted["sensitive"].csf.peak_cpd()) > 1.5 * fitted["paper"].csf(fitted["paper"].csf.peak_cpd())
    jnds = {}
    for name, p in paths.items():
        res = jndlab("profile", mesh_path("cow.obj"), "-o", tmp_path / f"{name}.npy", "--params", p)
        assert res.returncode == 0, res.stderr
        jnds[name] = np.load(tmp_path / f"{name}.npy")
    ok = jnds["paper"] < np.nanmax(jnds["paper"])
    assert np.median(jnds["sensitive"][ok] / jnds["paper"][ok]) < 0.8


# ----------------------------------------------------------------------------- bad logs


def _copy_panel(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_missing_column_names_file_and_column(panel, tmp_path):
    root = _copy_panel(panel, tmp_path / "d")
    bad = sorted(root.glob("sub-p02/ses-1/beh/*task-csf_beh.tsv"))[0]
    lines = bad.read_text().splitlines()
    header = lines[0].split("\t")
    k = header.index("intensity_used")
    bad.write_text("\n".join("\t".join(f for i, f in enumerate(ln.split("\t")) if i != k) for ln in lines) + "\n")
    with pytest.raises(LogError, match=r"sub-p02_ses-1_task-csf_beh.tsv: missing column 'intensity_used'"):
        read_folder(root)
    res = jndlab("fit", root, "-o", tmp_path / "p.toml", "--bootstrap", "0")
    assert res.returncode == 2 and "missing column 'intensity_used'" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    # --skip-bad analyses the rest and names the skipped file
    res = jndlab("fit", root, "-o", tmp_path / "p.toml", "--bootstrap", "0", "--skip-bad")
    assert res.returncode == 0, res.stderr
    assert "skipped" in res.stderr and bad.name in res.stderr
    assert bad.name not in "".join(tomllib.loads((tmp_path / "p.toml").read_text())["provenance"]["files"])


@pytest.mark.parametrize("corruption, message", [
    (lambda ln: ln.replace("\t", "\t\t", 1), "fields where the header has"),
    (lambda ln: "\t".join(["x" if i == 0 else f for i, f in enumerate(ln.split("\t"))]), "column 'trial' is 'x'"),
    (lambda ln: "\t".join(["7" if i == 9 else f for i, f in enumerate(ln.split("\t"))]), "column 'response' is '7'"),
])
def test_corrupt_row_names_file_and_line(panel, tmp_path, corruption, message):
    root = _copy_panel(panel, tmp_path / "d")
    bad = sorted(root.glob("sub-p01/ses-2/beh/*task-masking_beh.tsv"))[0]
    lines = bad.read_text().splitlines()
    lines[5] = corruption(lines[5])
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=rf"{bad.name}: line 6: .*{message}"):
        read_folder(root)


def test_unknown_task_and_missing_sidecar(panel, tmp_path):
    root = _copy_panel(panel, tmp_path / "d")
    src = sorted(root.glob("sub-p01/ses-1/beh/*task-csf_beh.tsv"))[0]
    src.rename(src.with_name(src.name.replace("task-csf", "task-flicker")))
    with pytest.raises(LogError, match="unknown task 'flicker'"):
        read_folder(root)
    root2 = _copy_panel(panel, tmp_path / "e")
    sorted(root2.glob("sub-p01/ses-1/beh/*task-csf_beh.json"))[0].unlink()
    with pytest.raises(LogError, match="missing sidecar"):
        read_folder(root2)


def test_empty_folder_and_options(tmp_path):
    with pytest.raises(LogError, match="no sub-\\*/ses-\\*/beh/\\*_beh.tsv logs found"):
        read_folder(tmp_path)
    with pytest.raises(ValueError, match="n_boot=-1"):
        FitOptions(n_boot=-1)
    with pytest.raises(ValueError, match="n_boot=5: must be 0 .* or a whole number >= 10"):
        FitOptions(n_boot=5)


def test_fit_folder_uses_only_non_dummy_conditions(tmp_path):
    write_session(tmp_path, "a", 1, "csf", PerceptualModel(), np.random.default_rng(0))
    res = fit_folder(tmp_path, FitOptions(n_boot=0))
    assert len(res.csf.frequency_cpd) == 8  # the dummy 2-cpd staircase is not a point of the fit
    assert res.thresholds["dummy"].sum() == 1


def test_what_the_data_do_not_determine_is_reported(tmp_path):
    # CSF sessions only: [masking] keeps the paper's values, and says so (stderr and provenance).
    write_session(tmp_path / "d", "a", 1, "csf", PerceptualModel(), np.random.default_rng(0))
    res = fit_folder(tmp_path / "d", FitOptions(n_boot=0))
    assert res.masking is None and any("masking not fitted" in w for w in res.warnings)
    cli = jndlab("fit", tmp_path / "d", "-o", tmp_path / "p.toml", "--bootstrap", "0")
    assert cli.returncode == 0 and "warning: masking not fitted" in cli.stderr and "not fitted" in cli.stdout
    prov = tomllib.loads((tmp_path / "p.toml").read_text())["provenance"]
    assert prov["masking_fitted"] is False and prov["slope_fitted"] is True


def test_a_truncated_completed_log_is_refused(panel, tmp_path):
    root = _copy_panel(panel, tmp_path / "d")
    tsv = sorted(root.glob("sub-p03/ses-1/beh/*task-csf_beh.tsv"))[0]
    side = tsv.with_suffix(".json")
    meta = json.loads(side.read_text())
    meta.update(state="completed", n_trials_logged=180)
    side.write_text(json.dumps(meta))
    read_log(tsv)  # consistent: fine
    tsv.write_text("\n".join(tsv.read_text().splitlines()[:50]) + "\n")
    with pytest.raises(LogError, match=r"49 trial rows, but its sidecar \(completed\) says 180"):
        read_log(tsv)


def test_fit_checks_every_output_before_writing_any(panel, tmp_path):
    (tmp_path / "plots").mkdir()
    (tmp_path / "plots" / "fig7_masking.pdf").write_bytes(b"old")
    res = jndlab("fit", panel, "-o", tmp_path / "p.toml", "--plots", tmp_path / "plots", "--bootstrap", "0")
    assert res.returncode == 2 and "fig7_masking.pdf: already exists" in res.stderr
    assert not (tmp_path / "p.toml").exists() and (tmp_path / "plots" / "fig7_masking.pdf").read_bytes() == b"old"
