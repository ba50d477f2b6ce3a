"""``jndlab ratings``: the rating table, its checks (issue 11's hostile inputs), the report, JSON and plots."""

from __future__ import annotations

import hashlib
import json
import re

import numpy as np
import pandas as pd
import pytest
from matplotlib.container import ErrorbarContainer
from PIL import Image

from analysis.logs import LogError, read_folder
from analysis.ratings import RatingOptions, add_scores, analyse, condition_scores, fig12, ratings_table
from analysis.ratings.power import StudyDesign, method_shift, simulate_ratings, simulated_table
from experiments.cli import main
from experiments.observers import SimulatedRater

from rating_logs import write_logs


def study(n_participants=6, *, effect=0.5, seed=0, n_references=2) -> pd.DataFrame:
    """A simulated study with the log's measure columns: jnd_score = level x (0.8, 1.0, 1.2) for jnd,
    roughness and uniform noise; mrms = 1e-4 x level (the same for the three methods, as MRMS matching makes it)."""
    rater = SimulatedRater()
    rows, y = simulate_ratings(StudyDesign.paper(n_references=n_references), n_participants, n_studies=1,
                               expected_rating=rater.expected_rating, noise_sd=0.5, shift=method_shift(effect),
                               participant_sd=0.3, reference_sd=0.2, rng=np.random.default_rng(seed))
    t = simulated_table(rows, y[0])
    t["jnd_score"] = t["noise_level"] * t["noise_method"].map({"jnd": 0.8, "roughness": 1.0, "uniform": 1.2})
    t["mrms"] = 1e-4 * t["noise_level"]
    return t.drop(columns=["fmpd"])


def checksum(root) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def run_cli(capsys, *argv):
    try:
        code = main(["ratings", *map(str, argv)])
    except SystemExit as exc:  # argparse's own errors (one line, exit 2: experiments.cli.OneLineParser)
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_table_leaves_out_dummies_and_reads_measures(tmp_path):
    t = study(3)
    write_logs(tmp_path, t, n_dummy=2)
    table = ratings_table(read_folder(tmp_path, tasks=("validation",)))
    assert len(table) == len(t) == 3 * 2 * 24  # 3 participants x 2 sessions x 24 stimuli; dummies left out
    assert table["rating"].tolist() == t.sort_values(["participant", "session", "trial"])["rating"].tolist()
    assert set(table["label"]) == {"JND1", "JND2", "Rough1", "Rough2", "Unif1", "Unif2"}
    assert table["jnd_score"].max() == pytest.approx(2.4) and table["mrms"].min() == pytest.approx(1e-4)
    assert not table["hidden_reference"].any()


def test_condition_scores_by_light_and_model(tmp_path):
    t = study(4, seed=2)
    write_logs(tmp_path, t)
    table, kind, _ = add_scores(ratings_table(read_folder(tmp_path, tasks=("validation",))))
    assert kind == "MOS"
    c = condition_scores(table, ("direction", "light", "noise_method", "noise_level"))
    assert len(c) == 2 * 2 * 6 and (c["n_participants"] == 4).all()
    one = c[(c["direction"] == "normal") & (c["light"] == "front") & (c["label"] == "JND1")].iloc[0]
    raw = t[(t["direction"] == "normal") & (t["light"] == "front") & (t["noise_method"] == "jnd") &
            (t["noise_level"] == 1)]
    assert one["mos"] == pytest.approx(raw.groupby("participant")["rating"].mean().mean())


# header = line 1, two dummy trials = lines 2-3, the second measured trial (raw row 1) = line 5
@pytest.mark.parametrize("column, text, message", [
    ("mrms", "-0.001", r"line 5: column 'mrms' is '-0.001', expected a finite number >= 0 or n/a"),
    ("mrms", "inf", r"line 5: column 'mrms' is 'inf', expected a finite number >= 0 or n/a"),
    ("jnd_score", "-inf", r"line 5: column 'jnd_score' is '-inf'"),
    ("noise_level", "-1", r"line 5: column 'noise_level' is '-1.0', expected a finite number >= 0"),
    ("rating", "99999999999999999999", r"line 5: column 'rating' holds a number too large to be a rating"),
    ("rating", "9223372036854775808", r"line 5: column 'rating' holds a number too large to be a rating"),
    ("rating", "7", r"line 5: rating 7 is outside 0-5"),
])
def test_bad_values_get_one_line_and_nothing_is_written(tmp_path, capsys, column, text, message):
    data = tmp_path / "data"
    write_logs(data, study(2), raw={("s001", "1", 1): {column: text}})
    before = checksum(data)
    code, out, err = run_cli(capsys, data, "--plots", tmp_path / "plots", "--json")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("jndlab ratings: error: ") and "Traceback" not in err
    assert re.search(message, err), err
    assert not (tmp_path / "plots").exists() and checksum(data) == before
    with pytest.raises(LogError, match=message):
        ratings_table(read_folder(data, tasks=("validation",)))


def test_report_text(tmp_path, capsys):
    write_logs(tmp_path, study(6, seed=3))
    code, out, err = run_cli(capsys, tmp_path, "--bootstrap", "200", "--per-stimulus")
    assert code == 0, err
    for expected in ("Screening (ITU-R BT.500 beta2):", "sub-s001: kept", "MOS per condition",
                     "Mixed model (statsmodels MixedLM, REML)", "jnd - uniform", "p_holm", "ICC(2,k)",
                     "Kendall's W", "split-half", "jnd_score", "mrms", "MOS per stimulus:"):
        assert expected in out, expected


def _no_nan(text):
    raise ValueError(f"non-strict JSON constant {text}")


@pytest.mark.slow  # draws and saves both figures (several seconds)
def test_json_is_strict_and_holds_every_part(tmp_path, capsys):
    t = study(3, seed=4)
    t = t[~(t["participant"].isin(["s002", "s003"]) & (t["reference"] == "m1"))]  # m1: one participant, no interval
    write_logs(tmp_path / "data", t)
    code, out, err = run_cli(capsys, tmp_path / "data", "--json", "--by", "model", "--bootstrap", "200",
                             "--plots", tmp_path / "plots")
    assert code == 0, err
    d = json.loads(out, parse_constant=_no_nan)
    assert d["score"] == "MOS" and d["ratings"] == len(t) and d["participants"] == ["s001", "s002", "s003"]
    assert {p["participant"] for p in d["screening"]["participants"]} == {"s001", "s002", "s003"}
    row = d["scores"][0]
    assert {"mos", "ci_low", "ci_high", "boot_low", "boot_high", "model"} <= set(row)
    assert any(r["ci_low"] is None for r in d["scores"])  # a group rated by one participant: no interval
    assert len(d["stimuli"]) == 24 and "ci_low" in d["stimuli"][0]
    assert {c["contrast"] for c in d["model"]["contrasts"]} == {"jnd - roughness", "jnd - uniform",
                                                                "roughness - uniform"}
    assert {m["measure"] for m in d["measures"]} == {"jnd_score", "mrms"}
    assert "icc_2_k" in d["agreement"]
    for name in ("fig12_ratings", "measures_scatter"):
        img = np.asarray(Image.open(tmp_path / "plots" / f"{name}.png").convert("L"), dtype=float)
        assert img.std() > 20 and (tmp_path / "plots" / f"{name}.pdf").stat().st_size > 10_000
    # a second run refuses to replace the plots, before computing
    code, out, err = run_cli(capsys, tmp_path / "data", "--plots", tmp_path / "plots")
    assert code == 2 and "already exists" in err and out == ""


def test_fig12_error_bars_are_the_t_intervals(tmp_path):
    t = study(5, seed=5)
    fig = fig12(t)
    ax = fig.axes[0]  # normal direction, MOS against MRMS
    bars = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    scores = condition_scores(t[t["direction"] == "normal"], ("noise_method", "noise_level"))
    assert len(bars) == len(scores) == 6
    for c, (_, r) in zip(bars, scores.iterrows()):
        segment = c.lines[2][0].get_segments()[0]
        assert segment[:, 1] == pytest.approx([r["ci_low"], r["ci_high"]])


def test_hidden_references_give_dmos():
    t = study(2, seed=6)
    refs = t.drop_duplicates(["participant", "session", "reference", "light"]).copy()
    refs["stimulus"], refs["noise_method"], refs["noise_level"] = refs["reference"], "none", 0.0
    refs["hidden_reference"], refs["rating"] = True, 1
    both = pd.concat([t, refs], ignore_index=True)
    scored, kind, _ = add_scores(both)
    assert kind == "DMOS" and len(scored) == len(t)
    # every stimulus rating minus the hidden reference's 1 of the same participant, session, mesh and light
    assert scored["score"].to_numpy() == pytest.approx(t["rating"].to_numpy() - 1.0)
    with pytest.raises(ValueError, match="has no hidden-reference rating"):
        add_scores(both[~((both["hidden_reference"]) & (both["session"] == "2"))])


def test_zscore_per_participant_and_constant_rater_left_out():
    t = study(3, seed=7)
    t.loc[t["participant"] == "s003", "rating"] = 2
    scored, _, left_out = add_scores(t, zscore=True)
    assert left_out == ["s003"] and set(scored["participant"]) == {"s001", "s002"}
    g = scored.groupby("participant")["score"]
    assert g.mean().to_numpy() == pytest.approx([0, 0], abs=1e-12) and g.std().to_numpy() == pytest.approx([1, 1])
    r = analyse(t, RatingOptions(zscore=True, n_boot=100, n_splits=50))
    assert r.left_out == ("s003",) and "z-scores" in r.lines()[0]


def test_measures_file_adds_a_column(tmp_path, capsys):
    t = study(4, seed=8)
    write_logs(tmp_path / "data", t)
    stimuli = t.drop_duplicates("stimulus")
    fmpd = pd.DataFrame({"stimulus": stimuli["stimulus"], "noise_method": stimuli["noise_method"],
                         "fmpd": stimuli["jnd_score"] * 0.01})
    listing = tmp_path / "measures.tsv"
    listing.write_text("# per-stimulus FMPD\n" + fmpd.to_csv(sep="\t", index=False))
    code, out, err = run_cli(capsys, tmp_path / "data", "--measures-file", listing, "--json", "--bootstrap", "100",
                             "--no-model")
    assert code == 0, err
    d = json.loads(out, parse_constant=_no_nan)
    m = {r["measure"]: r for r in d["measures"]}
    assert set(m) == {"jnd_score", "mrms", "fmpd"} and m["fmpd"]["srocc"] == pytest.approx(m["jnd_score"]["srocc"])
    assert d["model"] is None
    code, out, err = run_cli(capsys, tmp_path / "data", "--measure", "fmdp", "--bootstrap", "0")
    assert code == 2 and "--measure 'fmdp': no such per-stimulus column" in err
    listing.write_text("stimulus\tfmpd\nx.ply\tabc\n")
    code, out, err = run_cli(capsys, tmp_path / "data", "--measures-file", listing)
    assert code == 2 and "line 2: column 'fmpd' is 'abc', expected a finite number or n/a" in err


def test_options_are_checked_before_reading(tmp_path, capsys):
    write_logs(tmp_path / "data", study(2))
    (tmp_path / "afile").write_text("x")
    from jnd.perception import PerceptualModel
    from sim_logs import write_session

    write_session(tmp_path / "csf-only", "p01", 1, "csf", PerceptualModel(), np.random.default_rng(0), trials=3)
    for argv, message in (((tmp_path / "data", "--plots", tmp_path / "afile"), "is not a folder"),
                          ((tmp_path / "data", "--bootstrap", "-1"), "--bootstrap -1: must be a whole number"),
                          ((), "give the data folder DIR"),
                          ((tmp_path / "data", "--power"), "--power plans a study"),
                          ((tmp_path / "missing",), "no such data folder"),
                          ((tmp_path / "afile",), "afile: not a folder (a data folder holds sub-*/ses-*/beh/ logs)"),
                          ((tmp_path / "csf-only",), f"{tmp_path / 'csf-only'}: no validation logs (task-validation) "
                                                     "with ratings found")):
        code, out, err = run_cli(capsys, *argv)
        assert code == 2 and message in err and err.count("\n") == 1, (argv, err)


def test_power_command(capsys):
    code, out, err = run_cli(capsys, "--power", "--participants", "2,6", "--simulations", "300", "--effect", "0.4")
    assert code == 0, err
    assert "Power of the JND-vs-uniform contrast" in out and ("participants detect it" in out or "no size" in out)
    code, out, err = run_cli(capsys, "--power", "--participants", "2,4", "--simulations", "200", "--json")
    d = json.loads(out, parse_constant=_no_nan)
    assert [p["n_participants"] for p in d["power"]["points"]] == [2, 4]
    assert d["power"]["settings"]["n_stimuli"] == 60 and d["power"]["settings"]["n_sessions"] == 2
    code, out, err = run_cli(capsys, "--power", "--participants", "5:3")
    assert code == 2 and "--participants '5:3'" in err
