"""``jndlab demo``: the whole pipeline on an embedded default, offscreen, in about a minute and a half.

1. a panel of simulated observers (the paper's model, false-alarm and lapse rates of the protocols)
   runs every session of ``protocols/csf.toml`` and ``protocols/masking.toml`` through the real
   session runner (BIDS logs in ``OUT/data/``);
2. ``jndlab fit`` re-estimates the thresholds from those logs and fits CSF, masking and slope
   (``OUT/params.toml``, plots in ``OUT/plots/``);
3. ``jndlab profile`` computes the light-independent JND of the demo mesh (generated here, see
   :func:`demo_mesh`) with the fitted parameters; ``jndlab render`` draws it as a heat map like the
   paper's Fig. 11;
4. ``jndlab quantize`` sweeps 6-16 bits per coordinate and ``jndlab simplify`` simplifies the mesh
   until the next collapse would be visible;
5. a summary (fitted against true parameters, JND range, optimal bits, vertex reduction) is
   printed and written to ``OUT/summary.md``.

Every step is the command a user would type (run in-process); the demo is deterministic given its
seed (the logs' timestamps aside).
"""

from __future__ import annotations

import contextlib
import io
import json
import threading
import time
from pathlib import Path

import numpy as np

import checks
from analysis.defaults import DEFAULT_REPLICATES
from jnd.errors import JndlabError
from jnd.mesh import Mesh

from .manifest import OwnedFolder

REPO = Path(__file__).resolve().parents[1]
PROTOCOLS = REPO / "protocols"
#: What the demo writes at the top of its output folder; a file of the user's there is refused.
OWNED = ("data", "plots", "mesh", "profile", "figures", "quantization", "simplification", "true-params.toml",
         "params.toml", "summary.md", "summary.json")


def demo_mesh(seed: int = 2016) -> Mesh:
    """The demo's own mesh: a 10,242-vertex pebble with dense and coarse, smooth and rough regions.

    An icosphere subdivided 5 times (:func:`stimuli.geometry.icosphere`) whose vertices are pulled
    towards one pole (so faces are small there and large at the other pole, like the paper's horse,
    Fig. 13), given smooth low-frequency relief, a rough band (Gaussian relief of 1.2 % of the
    radius, seeded) on one side, and stretched into an ellipsoid.
    """
    from stimuli.geometry import icosphere

    rng = np.random.default_rng(seed)
    v, f = icosphere(5)
    pole = np.array([0.0, 0.45, 0.55])
    v = v + 0.55 * pole / np.linalg.norm(pole)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    x, y, z = v.T
    r = 1 + 0.08 * np.sin(3 * x + 1) * np.cos(2 * y) + 0.05 * np.sin(5 * z + 2 * x) + 0.03 * np.cos(7 * y - 3 * z)
    r += np.clip((x - 0.2) / 0.3, 0, 1) * 0.012 * rng.standard_normal(r.size)
    return Mesh(v * r[:, None] * np.array([1.3, 1.0, 0.8]), f, source=f"jndlab demo mesh (seed {seed})")


def _cli(*args) -> tuple[int, str]:
    """Run a ``jndlab`` command in this process; return its exit status and stdout."""
    from .cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main([str(a) for a in args])
    if code != 0:
        raise JndlabError(f"demo step failed: jndlab {' '.join(map(str, args))} (exit {code})")
    return code, buf.getvalue()


def _count_done(data_dir: Path) -> int:
    from analysis.log_format import METADATA_KEY, SIDECAR_GLOB

    done = 0
    for path in data_dir.glob(SIDECAR_GLOB):
        try:
            done += json.loads(path.read_text()).get(METADATA_KEY, {}).get("state") == "completed"
        except (OSError, json.JSONDecodeError, AttributeError):
            pass
    return done


def _panel(data_dir: Path, *, participants: int, sessions: int, seed: int, params: Path, progress: bool) -> list:
    from tqdm import tqdm

    from .session import simulate_panel

    total = participants * sessions * 2
    bar = tqdm(total=total, desc="  sessions", unit="session", disable=not progress, leave=False)
    stop = threading.Event()

    def watch():
        while not stop.wait(0.5):
            bar.n = _count_done(data_dir)
            bar.refresh()

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        results = simulate_panel([PROTOCOLS / "csf.toml", PROTOCOLS / "masking.toml"], data_dir=data_dir,
                                 participants=participants, sessions=sessions, seed=seed, params=params, processes=2)
    finally:
        stop.set()
        watcher.join()
        bar.n = _count_done(data_dir)
        bar.close()
    return results


def _say(text: str) -> None:
    print(text, flush=True)


def run_demo(output, *, participants: int = 5, sessions: int = 4, bootstrap: int = DEFAULT_REPLICATES, seed: int = 2016,
             overwrite: bool = False, progress: bool = True, say=_say) -> dict:
    """Run the demo into ``output``; returns the summary dict (also written as ``summary.md``).

    Every argument is checked before anything is written.  ``output`` may hold files of the user's:
    the demo writes only its own names there (:data:`OWNED`) and, with ``overwrite``, replaces only the
    files a previous demo wrote (:class:`experiments.manifest.OwnedFolder`).
    """
    participants = checks.integer("participants", participants, lo=1, hi=99)
    from .protocol import load_protocol

    limit = min(load_protocol(PROTOCOLS / name).session.sessions_per_participant for name in ("csf.toml", "masking.toml"))
    sessions = checks.integer("sessions", sessions, lo=1, hi=limit)
    bootstrap = checks.integer("bootstrap", bootstrap, lo=0, hi=100_000)
    if 0 < bootstrap < 10:  # analysis.fit.FitOptions' rule, checked before anything runs
        raise checks.CheckError(f"bootstrap={bootstrap!r}: must be 0 (no intervals) or a whole number >= 10")
    seed = checks.integer("seed", seed, lo=0, hi=2**63 - 1)
    out = Path(output)
    folder = OwnedFolder(out, command="jndlab demo", owned=OWNED)
    folder.prepare(overwrite=overwrite)
    try:
        return _run_stages(out, folder, participants=participants, sessions=sessions, bootstrap=bootstrap, seed=seed,
                           progress=progress, say=say)
    finally:
        folder.record("ended")


def _run_stages(out: Path, folder, *, participants: int, sessions: int, bootstrap: int, seed: int, progress: bool,
                say) -> dict:
    from jnd.params import load_params, model_to_toml
    from jnd.perception import PerceptualModel

    from .outputs import atomic_write_text, write_values

    for sub in ("plots", "mesh", "profile", "figures", "quantization", "simplification"):
        (out / sub).mkdir(exist_ok=True)
    timings = {}
    steps = 6

    def stage(k, text):
        if k > 1:
            folder.record("running")
        say(f"[{k}/{steps}] {text}")
        return time.perf_counter()

    t0 = time.perf_counter()
    truth = PerceptualModel()
    true_params = out / "true-params.toml"
    atomic_write_text(true_params, model_to_toml(truth))

    t = stage(1, f"simulated panel: {participants} observers x {sessions} sessions of csf.toml and masking.toml")
    results = _panel(out / "data", participants=participants, sessions=sessions, seed=seed, params=true_params,
                     progress=progress)
    n_trials = sum(r.n_logged for r in results)
    timings["panel"] = time.perf_counter() - t

    t = stage(2, f"jndlab fit: thresholds replayed from the logs, CSF, masking and slope fits, {bootstrap} simulated "
                 "experiments for the intervals")
    _, text = _cli("fit", out / "data", "-o", out / "params.toml", "--plots", out / "plots", "--bootstrap", bootstrap,
                   "--seed", seed, "--json")
    fit = json.loads(text)
    fitted = load_params(out / "params.toml")
    timings["fit"] = time.perf_counter() - t

    t = stage(3, "jndlab profile: light-independent JND of the demo mesh with the fitted parameters")
    mesh_path = out / "mesh" / "demo.ply"
    write_values(mesh_path, demo_mesh(seed), {})
    _, text = _cli("profile", mesh_path, "-o", out / "profile" / "demo_jnd.ply", "--light", "independent",
                   "--params", out / "params.toml", "--json")
    prof = json.loads(text)
    timings["profile"] = time.perf_counter() - t

    t = stage(4, "jndlab render: JND heat map (like the paper's Fig. 11)")
    from jnd.mesh import read_vertex_property

    jnd_values = read_vertex_property(out / "profile" / "demo_jnd.ply", "jnd")
    lo, hi = np.nanpercentile(jnd_values, [2, 98])
    _cli("render", mesh_path, "-o", out / "figures" / "jnd_heatmap.png", "--values", out / "profile" / "demo_jnd.ply",
         "--range", f"{lo:.6g},{hi:.6g}", "--light", "front")
    timings["render"] = time.perf_counter() - t

    t = stage(5, "jndlab quantize: S (Eq. 19) for 6-16 bits per coordinate")
    _, text = _cli("quantize", mesh_path, "--bits", "6-16", "--params", out / "params.toml", "--plot",
                   out / "quantization" / "S_vs_bits.png", "--json")
    quant = json.loads(text)
    atomic_write_text(out / "quantization" / "quantization.json", text)
    timings["quantize"] = time.perf_counter() - t

    t = stage(6, "jndlab simplify: edge collapses while the next one stays invisible (Eqs. 15-17)")
    _, text = _cli("simplify", mesh_path, "-o", out / "simplification" / "demo_simplified.ply", "--params",
                   out / "params.toml", "--json")
    simp = json.loads(text)
    atomic_write_text(out / "simplification" / "simplification.json", text)
    timings["simplify"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0

    summary = {
        "seed": seed,
        "panel": {"participants": participants, "sessions_per_task": sessions, "sessions": len(results),
                  "trials": n_trials},
        "true": _params(truth),
        "fitted": _params(fitted),
        "fit": fit,
        "jnd": {k: prof[k] for k in ("vertices", "jnd_min", "jnd_median", "jnd_max", "flagged_at_bound", "flagged_jump")},
        "quantization": {"bits": quant.get("bits"), "scores": quant.get("scores"), "optimal_bits": quant.get("optimal_bits")},
        "simplification": {k: simp.get(k) for k in ("vertices_before", "vertices_after", "vertex_reduction", "stopped",
                                                     "seconds")},
        "seconds": timings,
    }
    atomic_write_text(out / "summary.md", summary_markdown(summary))
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")
    return summary


def _params(model) -> dict:
    return {"csf_a": model.csf.a, "csf_f0": model.csf.f0, "csf_p": model.csf.p, "csf_peak_cpd": model.csf.peak_cpd(),
            "csf_peak_sensitivity": float(model.csf(model.csf.peak_cpd())), "masking_gain": model.masking.gain,
            "masking_s": model.masking.s, "masking_b": model.masking.b, "beta": model.psychometric.beta}


def summary_markdown(s: dict) -> str:
    names = {"csf_a": "CSF a", "csf_f0": "CSF f0", "csf_p": "CSF p", "csf_peak_cpd": "CSF peak (cpd)",
             "csf_peak_sensitivity": "CSF peak sensitivity", "masking_gain": "masking k1·k2^s",
             "masking_s": "masking s", "masking_b": "masking b", "beta": "psychometric β"}
    ci = s["fit"].get("ci95", {})
    boot = s["fit"].get("bootstrap", {})
    replicates = boot.get("replicates", 0)
    lines = [
        "# jndlab demo",
        "",
        f"Seed {s['seed']}. {s['panel']['participants']} simulated observers (the paper's model) ran "
        f"{s['panel']['sessions']} sessions of `protocols/csf.toml` and `protocols/masking.toml` through the real "
        "session runner; `jndlab fit` refitted the model from their logs.",
        "",
        "## Fitted against true parameters",
        "",
        "| parameter | true | fitted | 95 % interval |",
        "|---|---|---|---|",
    ]
    for k, label in names.items():
        interval = ci.get(k)
        iv = f"[{interval[0]:.4g}, {interval[1]:.4g}]" if interval else "—"
        lines.append(f"| {label} | {s['true'][k]:.4g} | {s['fitted'][k]:.4g} | {iv} |")
    j, q, m = s["jnd"], s["quantization"], s["simplification"]
    lines += [
        "",
        "(With s = 1 only k1·k2^s is identifiable, so the masking curve is compared through it.)",
        "",
        (f"The intervals come from a parametric bootstrap of the whole experiment with {replicates} simulated "
         f"experiments (`jndlab fit`'s default is {DEFAULT_REPLICATES}; `make coverage` measures how often such "
         "intervals cover the truth; one run's interval, or whether it covers the truth, says little on its own)."
         if replicates else "No intervals (`--bootstrap 0`)."),
        "",
        f"The masking thresholds belong to the {s['fit'].get('masking', {}).get('threshold_pair', {}).get('pair', 'target pair')}"
        " (the stimulus makes every other face pair change less; the simulated observers pooled every pair with the"
        " JND model).",
        "",
        "## The demo mesh",
        "",
        f"- light-independent JND of {j['vertices']} vertices: min {j['jnd_min']:.3g}, median {j['jnd_median']:.3g}, "
        f"max {j['jnd_max']:.3g} (model units; {j['flagged_at_bound']} at the search bound, {j['flagged_jump']} jumps)",
        f"- quantization: optimal {q['optimal_bits']} bits per coordinate (the lowest with S < 1); "
        + ", ".join(f"{b}: {sc:.3g}" for b, sc in zip(q["bits"] or [], q["scores"] or [])),
        f"- JND-driven simplification: {m['vertices_before']} -> {m['vertices_after']} vertices "
        f"({100 * m['vertex_reduction']:.1f} % fewer), stopped by {m['stopped']}",
        "",
        "![JND heat map](figures/jnd_heatmap.png)",
        "",
        "![CSF](plots/fig5_csf.png)",
        "",
        "![masking](plots/fig7_masking.png)",
        "",
        "![psychometric](plots/psychometric.png)",
        "",
        "![quantization](quantization/S_vs_bits.png)",
        "",
        "## Time",
        "",
        " · ".join(f"{k} {v:.1f} s" for k, v in s["seconds"].items()),
        "",
    ]
    return "\n".join(lines)


def print_summary(s: dict, say=_say) -> None:
    say("")
    ci = s["fit"].get("ci95", {})
    n = s["fit"].get("bootstrap", {}).get("replicates", 0)
    say(f"{'parameter':24s} {'true':>10s} {'fitted':>10s}   95 % interval ({n} simulated experiments)")
    for k in ("csf_a", "csf_f0", "csf_p", "csf_peak_cpd", "csf_peak_sensitivity", "masking_gain", "masking_s",
              "masking_b", "beta"):
        iv = ci.get(k)
        say(f"{k:24s} {s['true'][k]:10.4g} {s['fitted'][k]:10.4g}   " + (f"[{iv[0]:.4g}, {iv[1]:.4g}]" if iv else "-"))
    j, q, m = s["jnd"], s["quantization"], s["simplification"]
    say(f"JND of the demo mesh: min {j['jnd_min']:.3g}, median {j['jnd_median']:.3g}, max {j['jnd_max']:.3g}")
    say(f"optimal quantization: {q['optimal_bits']} bits per coordinate")
    say(f"simplification: {m['vertices_before']} -> {m['vertices_after']} vertices ({100 * m['vertex_reduction']:.1f} % fewer)")
    say(f"total {s['seconds']['total']:.0f} s")
