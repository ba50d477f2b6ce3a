"""``jndlab ratings DIR``: the analysis of a validation (rating) study; ``jndlab ratings --power``: planning one."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .common import positive_int, print_json

FIGURES = ("fig12_ratings", "measures_scatter")


def _participants(text: str) -> tuple[int, ...]:
    """``4,8,12`` or ``2:40`` or ``2:40:2`` (inclusive)."""
    try:
        if ":" in text:
            parts = [int(v) for v in text.split(":")]
            if len(parts) not in (2, 3):
                raise ValueError
            lo, hi = parts[0], parts[1]
            step = parts[2] if len(parts) == 3 else 1
            if step <= 0 or hi < lo:
                raise ValueError
            values = tuple(range(lo, hi + 1, step))
        else:
            values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--participants {text!r}: expected sizes like 4,8,12 or a range 2:40 or "
                                         "2:40:2") from None
    if not values or min(values) < 2 or max(values) > 1000 or list(values) != sorted(set(values)):
        raise argparse.ArgumentTypeError(f"--participants {text!r}: expected increasing sizes from 2 to 1000")
    return values


def register(sub) -> None:
    p = sub.add_parser(
        "ratings",
        help="analyse a validation study: screening, MOS with intervals, mixed model, agreement, metric "
             "correlations (Fig. 12); or plan one with --power",
        description="Read the validation logs (task-validation) of a data folder, leave out dummy trials, screen "
        "the participants (ITU-R BT.500), and report the mean opinion score (MOS) per condition and per stimulus "
        "with 95 % intervals (t, and a bootstrap over participants), a linear mixed model of the ratings "
        "(method x level x direction, random intercepts for participant and reference mesh) with Holm-corrected "
        "contrasts between noise methods, inter-rater agreement, and the correlations of each objective measure "
        "(jnd_score, mrms, ...) with the MOS.  With --power (and no DIR): simulate the validation protocol with "
        "its simulated rater to find how many participants detect a JND-vs-uniform difference.",
    )
    p.add_argument("data_dir", nargs="?", default=None, help="data folder with the validation logs")
    p.add_argument("--by", choices=("noise", "light", "model"), default="noise",
                   help="condition table by noise only (default), or also by light or by reference model")
    p.add_argument("--screening", choices=("bt500", "none"), default="bt500",
                   help="observer screening: ITU-R BT.500's beta2 test (default), or none")
    p.add_argument("--zscore", action="store_true", help="z-score each participant's ratings before pooling")
    p.add_argument("--random-method-effects", action="store_true",
                   help="let the method effect vary by participant and by mesh in the mixed model "
                        "(participant:method and reference:method variance components)")
    p.add_argument("--no-model", action="store_true", help="leave out the mixed model")
    p.add_argument("--measures-file", metavar="TSV", default=None,
                   help="more per-stimulus measures: a tab-separated file with a 'stimulus' column (e.g. the "
                        "stimulus list with an fmpd column); its numeric columns are correlated with the MOS too")
    p.add_argument("--measure", action="append", default=None, metavar="COLUMN",
                   help="correlate only this measure column (repeatable; default: jnd_score, mrms, fmpd and the "
                        "measures file's columns)")
    p.add_argument("--bootstrap", type=int, default=2000, metavar="N",
                   help="bootstrap replicates of the intervals (default 2000; 0: none)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstraps and simulations (default 0)")
    p.add_argument("--per-stimulus", action="store_true", help="also print the MOS table per stimulus")
    p.add_argument("--plots", metavar="PLOTDIR", default=None,
                   help="write fig12_ratings and measures_scatter as PNG and PDF")
    p.add_argument("--skip-bad", action="store_true", help="analyse the usable logs when some are not")
    p.add_argument("--json", action="store_true", help="print everything as (strict) JSON")
    p.add_argument("--overwrite", action="store_true", help="replace existing plot files")
    g = p.add_argument_group("planning a study (--power)")
    g.add_argument("--power", action="store_true",
                   help="simulate the protocol's design with its simulated rater: power of the JND-vs-uniform "
                        "contrast per number of participants")
    g.add_argument("--protocol", default="protocols/validation.toml",
                   help="validation protocol whose stimulus list, sessions and [simulation] rater are simulated "
                        "(default protocols/validation.toml)")
    g.add_argument("--effect", type=float, default=0.5, metavar="POINTS",
                   help="planted difference: uniform noise rated this many points above JND noise before "
                        "rounding (default 0.5; 0: the false-positive rate)")
    g.add_argument("--participants", type=_participants, default=tuple(range(2, 21)), metavar="SIZES",
                   help="numbers of participants to simulate: 4,8,12 or 2:40 or 2:40:2 (default 2:20)")
    g.add_argument("--simulations", type=positive_int, default=1000, metavar="N",
                   help="simulated studies per number of participants (default 1000)")
    g.add_argument("--participant-sd", type=float, default=0.5, metavar="POINTS",
                   help="SD of the participants' random intercepts (default 0.5)")
    g.add_argument("--reference-sd", type=float, default=0.3, metavar="POINTS",
                   help="SD of the meshes' random intercepts (default 0.3)")
    g.add_argument("--participant-method-sd", type=float, default=0.0, metavar="POINTS",
                   help="SD of a participant x method effect: the method effect differs between people (default 0; "
                        "> 0 analyses with random method effects, --engine mixedlm)")
    g.add_argument("--reference-method-sd", type=float, default=0.0, metavar="POINTS",
                   help="SD of a mesh x method effect: the method effect differs between meshes (default 0; "
                        "> 0 analyses with random method effects, --engine mixedlm)")
    g.add_argument("--noise-sd", type=float, default=None, metavar="POINTS",
                   help="the simulated rater's noise (default: the protocol's [simulation] noise_sd)")
    g.add_argument("--alpha", type=float, default=0.05, help="two-sided significance level (default 0.05)")
    g.add_argument("--target-power", type=float, default=0.8, help="power to reach (default 0.8)")
    g.add_argument("--engine", choices=("closed-form", "mixedlm"), default=None,
                   help="closed-form (the intercepts-only mixed model's exact result on a balanced design; fast; "
                        "the default) or mixedlm (fit the model to every simulated study; slow; the default with "
                        "method SDs)")
    p.set_defaults(func=run)


def _check_plots(plots, overwrite: bool) -> None:
    from checks import output_path

    folder = Path(plots)
    if folder.is_dir():
        for name in FIGURES:
            for fmt in ("png", "pdf"):
                output_path("--plots", folder / f"{name}.{fmt}", overwrite=overwrite)
    elif folder.exists() or folder.is_symlink():
        raise ValueError(f"{folder}: exists and is not a folder (--plots names a folder)")
    else:
        output_path("--plots", folder)


def _say_size(n_studies: int):
    def say(n: int) -> None:
        print(f"jndlab ratings: fitting {n_studies} simulated studies of {n} participants", file=sys.stderr,
              flush=True)
    return say


def run(args: argparse.Namespace) -> int:
    from checks import integer

    integer("--bootstrap", args.bootstrap, lo=0, hi=100_000)
    integer("--seed", args.seed, lo=0)
    if args.power:
        return run_power(args)
    if args.data_dir is None:
        raise ValueError("give the data folder DIR to analyse (or --power to plan a study)")
    if args.data_dir == "":
        raise ValueError("DIR '': must name a data folder")
    if args.plots is not None:
        if args.plots == "":
            raise ValueError("--plots '': must name a folder")
        _check_plots(args.plots, args.overwrite)

    from analysis.logs import read_folder
    from analysis.ratings import RatingOptions, analyse, fig12, fig_measures, ratings_table, read_measures_file

    from .fit import save_figures

    options = RatingOptions(screening=args.screening, zscore=args.zscore,
                            by={"noise": (), "light": ("light",), "model": ("model",)}[args.by],
                            n_boot=args.bootstrap,
                            measures=tuple(args.measure) if args.measure else None, model=not args.no_model,
                            random_method_effects=args.random_method_effects, seed=args.seed)
    measures = read_measures_file(args.measures_file) if args.measures_file else None
    folder = read_folder(args.data_dir, skip_bad=args.skip_bad, tasks=("validation",))
    for path, why in folder.skipped:
        print(f"jndlab ratings: skipped {why}", file=sys.stderr)
    table = ratings_table(folder)
    report = analyse(table, options, measures=measures)
    written = []
    if args.plots:
        unit = "z-score" if args.zscore else report.kind
        figures = {"fig12_ratings": fig12(report.table, score=unit, ylim=None if args.zscore else (0.0, 5.4)),
                   "measures_scatter": fig_measures(report.stimuli, list(report.measures), score=unit)}
        written = save_figures(figures, Path(args.plots), overwrite=args.overwrite)
    if args.json:
        print_json({**report.to_dict(), "written": [str(p) for p in written]})
        return 0
    for line in report.lines():
        print(line)
    if args.per_stimulus:
        cols = ["stimulus", "label", "direction", "mos", "ci_low", "ci_high", "boot_low", "boot_high",
                "n_participants", "jnd_score", "mrms"]
        print(f"{report.kind} per stimulus:")
        print(report.stimuli[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    for p in written:
        print(f"wrote {p}")
    return 0


def run_power(args: argparse.Namespace) -> int:
    from checks import number

    if args.data_dir is not None:
        raise ValueError(f"--power plans a study from --protocol; it does not read a data folder ({args.data_dir})")
    effect = number("--effect", args.effect, lo=-5, hi=5)
    participant_sd = number("--participant-sd", args.participant_sd, lo=0, hi=5)
    reference_sd = number("--reference-sd", args.reference_sd, lo=0, hi=5)
    pm_sd = number("--participant-method-sd", args.participant_method_sd, lo=0, hi=5)
    rm_sd = number("--reference-method-sd", args.reference_method_sd, lo=0, hi=5)
    alpha = number("--alpha", args.alpha, lo=0, hi=1, lo_open=True, hi_open=True)
    target = number("--target-power", args.target_power, lo=0, hi=1, lo_open=True, hi_open=True)
    method_effects = pm_sd > 0 or rm_sd > 0
    engine = args.engine or ("mixedlm" if method_effects else "closed-form")
    if method_effects and engine == "closed-form":
        raise ValueError("--engine closed-form: the closed form is the intercepts-only model; with "
                         "--participant-method-sd or --reference-method-sd use --engine mixedlm")
    if engine == "closed-form":
        from checks import memory_budget

        n_rows = max(args.participants) * 200  # generous bound on ratings per participant of a shipped design
        memory_budget(f"--simulations {args.simulations} x --participants {max(args.participants)}",
                      3 * 8.0 * args.simulations * n_rows, limit_bytes=2 * 2**30,
                      hint="fewer simulations or participants")

    import pandas as pd

    from analysis.ratings.power import StudyDesign, power_curve

    from ..observers import SimulatedRater
    from ..protocol import RatingProtocol, load_protocol

    protocol = load_protocol(args.protocol)
    if not isinstance(protocol, RatingProtocol):
        raise ValueError(f"--protocol {args.protocol}: is a {protocol.kind} protocol, not a validation (rating) one")
    sim = protocol.simulation
    rater = SimulatedRater(s50=sim.s50, exponent=sim.exponent, noise_sd=sim.noise_sd)
    noise_sd = number("--noise-sd", args.noise_sd, lo=0, hi=5) if args.noise_sd is not None else rater.noise_sd
    stimuli = pd.DataFrame([{"stimulus": e.stimulus, "reference": e.reference, "noise_method": e.noise_method,
                             "noise_level": float(e.noise_level), "direction": e.direction}
                            for e in protocol.entries])
    n_sessions = protocol.session.sessions_per_participant
    design = StudyDesign(stimuli, tuple(protocol.session.lights_of(s) for s in range(1, n_sessions + 1)))
    result = power_curve(design, args.participants, effect=effect, n_studies=args.simulations,
                         expected_rating=rater.expected_rating, noise_sd=noise_sd, participant_sd=participant_sd,
                         reference_sd=reference_sd, alpha=alpha, target=target, seed=args.seed, engine=engine,
                         participant_method_sd=pm_sd, reference_method_sd=rm_sd,
                         progress=None if engine == "closed-form" else _say_size(args.simulations))
    if args.json:
        print_json({"protocol": str(args.protocol), "rater": rater.to_dict(), "power": result.to_dict()})
    else:
        print(f"Planning {args.protocol}: simulated rater rule {rater.to_dict()['rule']} (s50 {rater.s50:g}, "
              f"exponent {rater.exponent:g}), the JND score taken as the noise level")
        for line in result.report():
            print(line)
    return 0
