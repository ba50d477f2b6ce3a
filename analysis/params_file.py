"""The text of ``params.toml``: the model sections :mod:`jnd.params` reads, plus fit provenance.

The model sections are written by :func:`jnd.params.model_to_toml` (one format, one writer); the
``[provenance]`` table records where the numbers came from: data files and counts, the options,
the 95 % intervals of the parametric bootstrap (:mod:`analysis.bootstrap`) with the Monte Carlo
error of every bound (``ci95_mc_se``, the CSF at each measured frequency in
``[provenance.csf_sensitivity]``), the slope's bias correction, which face pair the masking
thresholds belong to, and with masking at several frequencies the per-frequency fits and their
agreement test (``[provenance.masking_frequencies]``, :mod:`analysis.masking_frequencies`).
"""

from __future__ import annotations

import datetime as _dt
import math
from importlib import metadata

from jnd.params import model_to_toml

from .fit import FitOptions, FitResult


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if hasattr(v, "item"):  # numpy scalar
        return _toml_value(v.item())
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _table(name: str, d: dict) -> list[str]:
    lines = [f"[{name}]"]
    subs = []
    for k, v in d.items():
        if v is None:
            continue
        if isinstance(v, dict):
            subs.append((f"{name}.{k}", v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    out = lines + [""]
    for sub_name, sub in subs:
        out += _table(sub_name, sub)
    return out


def params_toml(result: FitResult, *, data_dir: str, options: FitOptions) -> str:
    """``params.toml`` text for a fit."""
    folder = result.folder
    t = result.thresholds
    try:
        version = metadata.version("jndlab")
    except metadata.PackageNotFoundError:  # running from a source tree
        version = "unknown"
    slope = {k: (list(v) if isinstance(v, tuple) else v) for k, v in result.slope_info.items()}
    if result.slope is not None:
        slope.update(gamma=result.slope.gamma, lapse=result.slope.lapse, rates_fitted=options.fit_rates,
                     n_trials=result.slope.n_trials, n_thresholds=result.slope.n_groups)
    intervals = result.intervals_summary()
    provenance = {
        "software": f"jndlab {version}",
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "data_dir": str(data_dir),
        "files": folder.files if folder else [],
        "skipped_files": [f"{p}: {why}" for p, why in folder.skipped] if folder else [],
        "participants": sorted(t["participant"].unique().tolist()),
        "n_sessions_csf": int(t[t["task"] == "csf"].groupby(["participant", "session"]).ngroups),
        "n_sessions_masking": int(t[t["task"] == "masking"].groupby(["participant", "session"]).ngroups),
        "n_staircases": int(len(t)),
        "n_dummy_staircases_excluded": int(t["dummy"].astype(bool).sum()),
        "csf_rms_residual_log10": result.csf.rms_residual,
        "masking_fitted": result.masking is not None,
        "slope_fitted": result.slope is not None,
        "warnings": list(result.warnings),
        "masking_gain_k1_k2s": result.masking.gain if result.masking else None,
        "masking_k2_fixed": result.model.masking.k2,
        "masking_note": "only k1*k2**s is identifiable; k2 is fixed at the paper's value and k1 = gain / k2**s",
        "masking_threshold_pair": result.masking_pair or None,
        "masking_frequencies": result.masking_frequencies.to_dict() if result.masking_frequencies else None,
        "bootstrap_replicates": int(options.n_boot),
        "bootstrap_seed": int(options.seed),
        "bootstrap": intervals.get("bootstrap"),
        "ci95": intervals.get("ci95"),
        "ci95_mc_se": intervals.get("ci95_mc_se"),
        "csf_sensitivity": intervals.get("csf_sensitivity"),
        "masking_threshold_norm": intervals.get("masking_threshold_norm"),
        "slope": slope,
    }
    return model_to_toml(result.model) + "\n" + "\n".join(_table("provenance", provenance))
