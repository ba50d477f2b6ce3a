"""``jndlab ratings DIR``: mean subjective scores of a validation study, and Fig. 12."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser(
        "ratings",
        help="mean subjective score per noise type and level, light and model, against MRMS (paper Fig. 12)",
        description="Read the validation logs (task-validation) of a data folder, leave out dummy trials, and "
        "print the mean subjective score (MSS) per noise direction, method and level, with its standard error, "
        "count and mean MRMS; per light and per model with --by.",
    )
    p.add_argument("data_dir", help="data folder with sub-*/ses-*/*_task-validation_beh.tsv logs")
    p.add_argument("--by", choices=("noise", "light", "model"), default="noise",
                   help="group by noise only (default), or also by light or by reference model")
    p.add_argument("--plots", metavar="PLOTDIR", default=None, help="write fig12_ratings.png and .pdf")
    p.add_argument("--skip-bad", action="store_true", help="analyse the usable logs when some are not")
    p.add_argument("--json", action="store_true", help="print the table as JSON records")
    p.add_argument("--overwrite", action="store_true", help="replace existing plot files")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from analysis.logs import read_folder
    from analysis.ratings import fig12, mean_scores, ratings_table

    from .common import print_json
    from .fit import save_figures

    folder = read_folder(args.data_dir, skip_bad=args.skip_bad, tasks=("validation",))
    for path, why in folder.skipped:
        print(f"jndlab ratings: skipped {why}", file=sys.stderr)
    table = ratings_table(folder)
    extra = {"noise": (), "light": ("light",), "model": ("reference",)}[args.by]
    scores = mean_scores(table, by=("direction", *extra, "noise_method", "noise_level"))
    written = []
    if args.plots:
        written = save_figures({"fig12_ratings": fig12(table)}, Path(args.plots), overwrite=args.overwrite)
    if args.json:
        print_json({"ratings": int(len(table)), "participants": sorted(table["participant"].unique()),
                    "scores": scores.to_dict(orient="records"), "written": [str(p) for p in written]})
    else:
        print(f"{len(table)} ratings from {table['participant'].nunique()} participants (dummy trials left out)")
        cols = ["direction", *extra, "label", "mss", "sem", "n", "mrms"]
        print(scores[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
        for p in written:
            print(f"wrote {p}")
    return 0
