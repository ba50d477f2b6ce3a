"""``jndlab demo``: the whole pipeline on an embedded default (see :mod:`experiments.demo`)."""

from __future__ import annotations

import argparse

import checks

from analysis.defaults import DEFAULT_REPLICATES


def register(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="run the whole pipeline offscreen on an embedded default: simulated panel, fit, JND profile, "
        "heat map, quantization, simplification",
        description="A simulated panel through protocols/csf.toml and protocols/masking.toml (BIDS logs), "
        "jndlab fit, then jndlab profile / render / quantize / simplify on a mesh the demo generates, and a "
        "summary in OUT/summary.md. The demo writes only its own names in OUT and keeps a manifest of what it "
        "wrote: --overwrite replaces only those files, and a file of yours where the demo writes is refused.",
    )
    p.add_argument("-o", "--output", default="demo-output", help="output folder (default demo-output)")
    p.add_argument("--participants", default="5", help="simulated observers (default 5)")
    p.add_argument("--sessions", default="4", help="sessions per observer and task (default 4, at most the protocols')")
    p.add_argument("--bootstrap", default=str(DEFAULT_REPLICATES),
                   help=f"simulated experiments of the fit's parametric bootstrap (default {DEFAULT_REPLICATES}, "
                   "jndlab fit's; 0: none)")
    p.add_argument("--seed", default="2016", help="seed of everything (default 2016)")
    p.add_argument("--overwrite", action="store_true", help="replace the output of a previous demo (only its files)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..demo import print_summary, run_demo

    if not args.output:
        raise checks.CheckError("-o '': must name an output folder (the path is empty)")
    if 0 < checks.integer("--bootstrap", args.bootstrap, lo=0, hi=100_000) < 10:  # jndlab fit's rule, checked first
        raise checks.CheckError(f"--bootstrap {args.bootstrap!r}: must be 0 (no intervals) or a whole number >= 10")
    summary = run_demo(args.output, participants=checks.integer("--participants", args.participants, lo=1, hi=99),
                       sessions=checks.integer("--sessions", args.sessions, lo=1),
                       bootstrap=checks.integer("--bootstrap", args.bootstrap, lo=0, hi=100_000),
                       seed=checks.integer("--seed", args.seed, lo=0, hi=2**63 - 1), overwrite=args.overwrite,
                       progress=not args.quiet)
    print_summary(summary)
    print(f"wrote {args.output}/summary.md")
    return 0
