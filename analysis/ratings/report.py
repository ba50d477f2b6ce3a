"""The whole analysis of a rating study, in the order a lab reads it.

1. Screening (ITU-R BT.500's beta2 test, on by default): rejected participants are left out of
   everything that follows and named, with why.
2. Scores: the rating, z-scored per participant on request, DMOS where the study has hidden
   references (:mod:`.table`).
3. MOS per condition and per stimulus with t and bootstrap 95 % intervals (:mod:`.scores`).
4. The mixed model and the contrasts between methods (:mod:`.model`).
5. Agreement (:mod:`.agreement`).
6. Correlations of the per-stimulus MOS with each objective measure (:mod:`.measures`).

Every number is seeded (``RatingOptions.seed``): the same folder gives the same report.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from checks import integer, one_of

from ..json_values import strict_json

from .agreement import Agreement, agreement
from .measures import MeasureCorrelation, correlations_report, measure_correlations
from .model import MixedModelResult, fit_mixed_model, model_report
from .scores import CONDITION, condition_scores, stimulus_scores
from .screening import Screening, bt500_screening, no_screening
from .table import MEASURE_COLUMNS, add_scores


@dataclass(frozen=True)
class RatingOptions:
    """How to analyse a rating study.

    Parameters
    ----------
    screening : {"bt500", "none"}
    zscore : bool
        Z-score each participant's ratings before pooling.
    by : tuple of str
        Extra grouping of the condition table: ``()``, ``("light",)`` or ``("model",)``.
    n_boot : int
        Bootstrap replicates of the intervals (MOS over participants, correlations over stimuli).
    n_splits : int
        Random splits of the split-half correlation.
    measures : tuple of str, optional
        Measure columns to correlate with the MOS (default: every known one present).
    model : bool
        Fit the mixed model.
    random_method_effects : bool
        Add ``participant:method`` and ``reference:method`` variance components (:mod:`.model`).
    seed : int
    """

    screening: str = "bt500"
    zscore: bool = False
    by: tuple[str, ...] = ()
    n_boot: int = 2000
    n_splits: int = 1000
    measures: tuple[str, ...] | None = None
    model: bool = True
    random_method_effects: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        one_of("screening", self.screening, ("bt500", "none"))
        for extra in self.by:
            one_of("by", extra, ("light", "model"))
        integer("n_boot", self.n_boot, lo=0, hi=100_000)
        integer("n_splits", self.n_splits, lo=0, hi=100_000)
        integer("seed", self.seed, lo=0)


@dataclass(frozen=True)
class RatingsReport:
    kind: str
    n_ratings: int
    participants: tuple[str, ...]
    screening: Screening
    left_out: tuple[str, ...]
    conditions: pd.DataFrame = field(repr=False)
    stimuli: pd.DataFrame = field(repr=False)
    model: MixedModelResult | None
    model_error: str | None
    agreement: Agreement
    measures: tuple[MeasureCorrelation, ...]
    options: RatingOptions
    table: pd.DataFrame = field(repr=False)

    def to_dict(self) -> dict:
        """Everything, as JSON-ready values (NaN and infinities are None: strict JSON)."""
        o = self.options
        return strict_json({
            "score": self.kind, "ratings": self.n_ratings, "participants": list(self.participants),
            "options": {"screening": o.screening, "zscore": o.zscore, "by": list(o.by), "bootstrap": o.n_boot,
                        "split_half_splits": o.n_splits, "random_method_effects": o.random_method_effects,
                        "seed": o.seed},
            "screening": self.screening.to_dict(), "left_out_not_z_scorable": list(self.left_out),
            "scores": self.conditions.to_dict(orient="records"),
            "stimuli": self.stimuli.to_dict(orient="records"),
            "model": self.model.to_dict() if self.model else None, "model_error": self.model_error,
            "agreement": self.agreement.to_dict(),
            "measures": [m.to_dict() for m in self.measures],
        })

    def lines(self) -> list[str]:
        """The readable report."""
        kept = [p for p in self.participants if p in self.screening.kept and p not in self.left_out]
        unit = "z-scores" if self.options.zscore else "rating points 0-5"
        out = [f"{self.n_ratings} ratings from {len(self.participants)} participants (dummy trials left out); "
               f"analysed: {len(kept)} participants, {len(self.table)} ratings; scores: {self.kind} in {unit}",
               f"Screening ({self.screening.method}):"]
        for p in self.screening.participants:
            out.append(f"  sub-{p.participant}: {p.reason}")
        if self.screening.note:
            out.append(f"  note: {self.screening.note}")
        for p in self.left_out:
            out.append(f"  sub-{p}: left out: the same rating everywhere, cannot be z-scored")
        cols = ["direction", *self.options.by, "label", "mos", "ci_low", "ci_high", "boot_low", "boot_high",
                "n_participants", "n_ratings", "mrms"]
        out.append(f"{self.kind} per condition (95 % intervals over participants: t, then bootstrap):")
        out += ["  " + s for s in self.conditions[cols].to_string(
            index=False, float_format=lambda v: f"{v:.4g}").splitlines()]
        if self.model is not None:
            out += model_report(self.model)
        elif self.model_error:
            out.append(f"Mixed model: not fitted ({self.model_error})")
        out += self.agreement.report()
        out += correlations_report(list(self.measures))
        return out


def merge_measures(table: pd.DataFrame, measures: pd.DataFrame | None) -> pd.DataFrame:
    """``table`` with the per-stimulus columns of ``measures`` (keyed by ``stimulus``) joined in;
    a column of the same name in the table is replaced."""
    if measures is None:
        return table
    cols = [c for c in measures.columns if c != "stimulus"]
    return table.drop(columns=[c for c in cols if c in table]).merge(measures, on="stimulus", how="left")


def analyse(table: pd.DataFrame, options: RatingOptions = RatingOptions(), *,
            measures: pd.DataFrame | None = None) -> RatingsReport:
    """Analyse a rating table (:func:`analysis.ratings.table.ratings_table`) as the module docstring says.

    Parameters
    ----------
    measures : pandas.DataFrame, optional
        More per-stimulus measures (a ``stimulus`` column and numeric columns, e.g. from
        :func:`analysis.ratings.table.read_measures_file`).
    """
    rng = np.random.default_rng(options.seed)
    participants = tuple(sorted(table["participant"].unique()))
    screening = bt500_screening(table) if options.screening == "bt500" else no_screening(table)
    kept = table[table["participant"].isin(screening.kept)]
    scored, kind, left_out = add_scores(kept, zscore=options.zscore)
    scored = merge_measures(scored, measures)
    extra = [c for c in (measures.columns if measures is not None else []) if c != "stimulus"]
    names = options.measures or tuple(dict.fromkeys([*MEASURE_COLUMNS, *extra]))
    conditions = condition_scores(scored, (CONDITION[0], *options.by, *CONDITION[1:]), n_boot=options.n_boot,
                                  rng=rng)
    stimuli = stimulus_scores(scored, n_boot=options.n_boot, rng=rng)
    more = [c for c in extra if c not in stimuli]
    if more:
        stimuli = stimuli.merge(scored.groupby("stimulus", sort=True)[more].mean().reset_index(), on="stimulus",
                                how="left")
    for m in options.measures or ():
        have = int(stimuli[m].notna().sum()) if m in stimuli else 0
        if have < 4:
            known = [c for c in (*MEASURE_COLUMNS, *extra) if c in stimuli and stimuli[c].notna().sum() >= 4]
            why = "no such per-stimulus column" if m not in stimuli else f"only {have} stimuli have a value"
            raise ValueError(f"--measure {m!r}: {why} (4 needed; measure columns with values: "
                             f"{', '.join(known) or 'none'})")
    model, model_error = None, None
    if options.model:
        try:
            model = fit_mixed_model(scored, random_method_effects=options.random_method_effects)
        except (ValueError, np.linalg.LinAlgError) as exc:
            model_error = str(exc).splitlines()[0]
    agree = agreement(scored, n_splits=options.n_splits, rng=rng)
    corr = measure_correlations(stimuli, names, n_boot=options.n_boot, rng=rng)
    return RatingsReport(kind, int(len(table)), participants, screening, tuple(left_out), conditions, stimuli, model,
                         model_error, agree, tuple(corr), options, scored)
