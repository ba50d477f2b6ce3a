"""The rating-based validation study (paper §5): mean subjective scores and Fig. 12.

Each rating row names its reference model, noise method (``jnd``, ``roughness``, ``uniform``), level
(1: near threshold, 2: supra-threshold), direction (``normal`` or ``random``), light (``front`` or
``top-left``) and, when the stimulus list gave it, the stimulus's MRMS.  Dummy trials are left out.
The mean subjective score (MSS) of a condition is the mean rating over participants, models and
lights unless grouped by them; its standard error is across the ratings.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from .logs import Folder, LogError

METHOD_LABELS = {"jnd": "JND", "roughness": "Rough", "uniform": "Unif"}


def ratings_table(folder: Folder) -> pd.DataFrame:
    """All non-dummy ratings of the folder's ``validation`` logs, with participant and session."""
    frames = []
    for log in folder.of_task("validation"):
        t = log.trials[~log.trials["dummy"].astype(bool)].copy()
        t["participant"] = log.participant
        t["session"] = log.session
        if "mrms" in t:
            t["mrms"] = pd.to_numeric(t["mrms"].replace("n/a", np.nan), errors="coerce")
        else:
            t["mrms"] = np.nan
        bad = ~t["rating"].between(0, 5)
        if bad.any():
            raise LogError(f"{log.tsv}: rating {int(t.loc[bad, 'rating'].iloc[0])} is outside 0-5")
        frames.append(t)
    if not frames:
        raise LogError("no validation logs (task-validation) with ratings found")
    out = pd.concat(frames, ignore_index=True)
    out["label"] = [f"{METHOD_LABELS.get(m, m)}{int(lv) if float(lv).is_integer() else lv}"
                    for m, lv in zip(out["noise_method"], out["noise_level"])]
    return out


def mean_scores(table: pd.DataFrame, by=("direction", "noise_method", "noise_level")) -> pd.DataFrame:
    """MSS, its standard error, the number of ratings and the mean MRMS per group."""
    g = table.groupby(list(by), sort=True)
    out = g.agg(mss=("rating", "mean"), sd=("rating", "std"), n=("rating", "size"), mrms=("mrms", "mean"),
                label=("label", "first")).reset_index()
    out["sem"] = out["sd"] / np.sqrt(out["n"])
    return out.drop(columns=["sd"])


def fig12(table: pd.DataFrame) -> Figure:
    """Fig. 12: per noise direction (rows), MSS vs MRMS (a, d), per light (b, e), per model (c, f)."""
    directions = [d for d in ("normal", "random") if d in set(table["direction"])] or sorted(set(table["direction"]))
    fig = Figure(figsize=(14, 4.2 * len(directions)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(directions), 3))
    colors = {"jnd": "C0", "roughness": "C1", "uniform": "C2"}
    for row, direction in zip(axes, directions):
        t = table[table["direction"] == direction]
        by_noise = mean_scores(t)
        ax = row[0]
        for _, r in by_noise.iterrows():
            x = r["mrms"] if np.isfinite(r["mrms"]) else np.nan
            ax.errorbar(x, r["mss"], yerr=r["sem"], fmt="o", color=colors.get(r["noise_method"], "k"), capsize=2)
            if np.isfinite(x):
                ax.annotate(r["label"], (x, r["mss"]), textcoords="offset points", xytext=(4, 4), fontsize=8)
        ax.set_xlabel("MRMS (relative to the bounding-box diagonal)")
        ax.set_title(f"noise in {direction} direction: MSS against MRMS")
        labels = list(dict.fromkeys(by_noise.sort_values(["noise_method", "noise_level"])["label"]))
        lights = sorted(set(t["light"]))
        width = 0.8 / max(len(lights), 1)
        for k, light in enumerate(lights):
            m = mean_scores(t[t["light"] == light]).set_index("label").reindex(labels)
            row[1].bar(np.arange(len(labels)) + (k - (len(lights) - 1) / 2) * width, m["mss"], width,
                       yerr=m["sem"], capsize=2, label=f"{light} light")
        row[1].set_xticks(np.arange(len(labels)), labels)
        row[1].legend(fontsize=8)
        row[1].set_title("per light")
        models = sorted(set(t["reference"]))
        for model in models:
            m = mean_scores(t[t["reference"] == model]).set_index("label").reindex(labels)
            row[2].plot(np.arange(len(labels)), m["mss"], "o-", label=model)
        row[2].set_xticks(np.arange(len(labels)), labels)
        row[2].legend(fontsize=8)
        row[2].set_title("per model")
        for ax in row:
            ax.set_ylim(0, 5.4)
            ax.set_ylabel("Mean Subjective Score")
            ax.grid(True, alpha=0.3)
    return fig
