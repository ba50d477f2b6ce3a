"""``jndlab fit DIR -o params.toml``: fit CSF, masking and the psychometric slope from session logs."""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import checks

from analysis.defaults import DEFAULT_REPLICATES


def register(sub) -> None:
    p = sub.add_parser(
        "fit",
        help="fit CSF (Eq. 6), masking (Eq. 7) and slope (Eq. 11) from BIDS session logs; write params.toml",
        description="Re-estimate every staircase from its logged trials, fit the Mannos-Sakrison CSF, Daly's "
        "masking and a joint-ML psychometric slope, with bootstrap confidence intervals; write params.toml "
        "(read by `jndlab profile --params`) and the paper's Fig. 5 / Fig. 7 style plots.",
    )
    p.add_argument("data_dir", help="data folder with sub-*/ses-*/beh/*_beh.tsv logs (a BIDS dataset written by jndlab run)")
    p.add_argument("-o", "--output", default="params.toml", help="parameters file to write (default params.toml)")
    p.add_argument("--plots", metavar="PLOTDIR", default=None, help="write fig5_csf, fig7_masking, psychometric (and masking_frequencies with "
                   "masking at several frequencies) as PNG and PDF")
    p.add_argument("--bootstrap", default=str(DEFAULT_REPLICATES), metavar="N",
                   help=f"simulated experiments of the parametric bootstrap, which gives every 95 %% interval and the "
                        f"slope's bias correction (default {DEFAULT_REPLICATES}, the coverage benchmark's; at least 10; "
                        "0: no intervals and the raw ML slope)")
    p.add_argument("--seed", default="0", help="seed of the simulated experiments (default 0)")
    p.add_argument("--fit-rates", action="store_true", help="also fit the false-alarm and lapse rates")
    p.add_argument("--skip-bad", action="store_true", help="analyse the usable logs when some are not (and list the others)")
    p.add_argument("--json", action="store_true", help="print the fitted parameters and intervals as JSON")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.set_defaults(func=run)


FIGURES = ("fig5_csf", "fig7_masking", "psychometric", "masking_frequencies")


def figure_paths(folder: Path, names) -> list[Path]:
    return [folder / f"{name}.{fmt}" for name in names for fmt in ("png", "pdf")]


def check_outputs(output: str, plots: str | None, *, overwrite: bool) -> None:
    """Every file ``fit`` will write, checked before anything is read or written: ``-o`` a writable new file
    (or ``--overwrite``), ``--plots`` a folder (created if missing) whose figure files are new."""
    checks.output_path("-o", output, overwrite=overwrite, suffixes=(".toml",))
    if plots is None:
        return
    if not plots:
        raise checks.CheckError("--plots '': must name a folder for the figures (the path is empty)")
    folder = Path(plots)
    if folder.exists() and not folder.is_dir():
        raise checks.CheckError(f"--plots {plots!r}: exists and is not a folder")
    if not folder.exists() and not folder.parent.is_dir():
        raise checks.CheckError(f"--plots {plots!r}: its parent folder {folder.parent} does not exist")
    if folder.is_dir():
        for target in figure_paths(folder, FIGURES):
            checks.output_path("--plots", target, overwrite=overwrite)


def save_figures(figures: dict, folder: Path, *, overwrite: bool) -> list[Path]:
    from ..outputs import atomic_write_bytes

    targets = [(name, fmt, folder / f"{name}.{fmt}") for name in figures for fmt in ("png", "pdf")]
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, fmt, target in targets:
        buf = io.BytesIO()
        figures[name].savefig(buf, format=fmt, dpi=150)
        written.append(atomic_write_bytes(target, buf.getvalue(), overwrite=overwrite))
    return written


def run(args: argparse.Namespace) -> int:
    from analysis.fit import FitOptions, fit_folder
    from analysis.params_file import params_toml
    from analysis.plots import all_figures

    from ..outputs import atomic_write_text
    from .common import print_json

    check_outputs(args.output, args.plots, overwrite=args.overwrite)
    out = Path(args.output)
    n_boot = checks.integer("--bootstrap", args.bootstrap, lo=0, hi=100_000)
    if 0 < n_boot < 10:
        raise checks.CheckError(f"--bootstrap {args.bootstrap!r}: must be 0 (no intervals) or a whole number >= 10")
    options = FitOptions(n_boot=n_boot, seed=checks.integer("--seed", args.seed, lo=0, hi=2**63 - 1),
                         fit_rates=args.fit_rates, skip_bad=args.skip_bad)
    result = fit_folder(args.data_dir, options)
    for path, why in result.folder.skipped:
        print(f"jndlab fit: skipped {why}", file=sys.stderr)
    for warning in result.warnings:
        print(f"jndlab fit: warning: {warning}", file=sys.stderr)
    written = [atomic_write_text(out, params_toml(result, data_dir=args.data_dir, options=options),
                                 overwrite=args.overwrite)]
    if args.plots:
        written += save_figures(all_figures(result), Path(args.plots), overwrite=args.overwrite)
    summary = {**result.summary(), "written": [str(p) for p in written],
               "skipped": [str(p) for p, _ in result.folder.skipped]}
    if args.json:
        print_json(summary)
    else:
        m = result.model
        print(f"CSF (Eq. 6): a = {m.csf.a:.3f}, f0 = {m.csf.f0:.5f}, p = {m.csf.p:.3f} (peak {m.csf.peak_cpd():.2f} cpd)")
        if result.masking is not None:
            print(f"masking (Eq. 7): k1*k2^s = {m.masking.gain:.4f}, s = {m.masking.s:.3f}, b = {m.masking.b:.3f}")
        else:
            print("masking (Eq. 7): not fitted (no masking data); params.toml keeps the paper's values")
        if result.masking_frequencies is not None:
            print("masking per frequency (normalised by the CSF at each; the preliminary check of section 3.3.2):")
            for line in result.masking_frequencies.lines():
                print(line)
        info = result.slope_info
        if info:
            ci = info.get("beta_ci95")
            print(f"slope (Eq. 11): beta = {m.psychometric.beta:.3f}" + (f" [95 % {ci[0]:.2f}, {ci[1]:.2f}]" if ci else "")
                  + (f" (ML {info['beta_ml']:.3f}, bias x{info['bias_ratio']:.3f})" if "bias_ratio" in info else ""))
        if result.bootstrap is not None:
            iv = result.bootstrap.intervals
            peak = iv["csf_peak_sensitivity"]
            print(f"95 % intervals from {args.bootstrap} simulated experiments: CSF peak sensitivity "
                  f"[{peak['lower']:.1f}, {peak['upper']:.1f}]"
                  + (f", masking gain [{iv['masking_gain']['lower']:.3f}, {iv['masking_gain']['upper']:.3f}]"
                     if "masking_gain" in iv else "") + " (all in params.toml's provenance, with their Monte Carlo error)")
        for p in written:
            print(f"wrote {p}")
    return 0
