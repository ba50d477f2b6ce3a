"""The paper's hypothesis as a linear mixed-effects model, with contrasts between noise methods.

Model (statsmodels ``MixedLM``, REML)::

    score = cell(method, level, direction) + light + a_participant + b_reference + e

with one fixed mean per observed method x level x direction cell (the full factorial
``method * level * direction`` in cell-means form), a sum-coded fixed effect of the light (so
that a cell's coefficient is its mean over lights), and random intercepts ``a ~ N(0, s_p**2)`` for
the participant and ``b ~ N(0, s_r**2)`` for the reference mesh, ``e ~ N(0, s_e**2)``.  A factor
with one value in the data (one direction, one light) drops out.

Participant and reference are *crossed* (every participant rates every mesh), which ``MixedLM``
expresses only as variance components: all rows form a single group, the group has no random
intercept of its own (``exog_re`` with no column), and each factor is a variance component whose
design matrix holds one indicator column per participant (per mesh), all sharing one variance.
Nesting one factor in the other (``groups=participant``) would instead give every participant their
own, independent mesh effects.  ``tests/test_ratings_model.py`` checks the formulation against the
ANOVA estimators, which REML equals on balanced data.  The REML fit is the best of two optimiser runs,
with components near 0 also tried at 0 (:func:`_best_reml`: MixedLM's lbfgs alone can stop short when a
variance belongs on its boundary), and the fixed effects' covariance is the plug-in ``(X' V^-1 X)^-1``
(:func:`_fixed_covariance`).

``random_method_effects=True`` adds the variance components ``participant:method`` and
``reference:method`` (one intercept per participant x method, per mesh x method): the method
effect may then differ between participants and between meshes, and a contrast between methods is
judged against that spread (Barr et al. 2013's advice to keep the random structure maximal).  With
the shipped 5 meshes its tests are much weaker; without it they assume the method effect is the
same on every mesh and for everyone.

Contrasts.  A method's marginal mean is the mean of its cells' coefficients over the level x
direction cells (equal weights); the contrast between two methods is the difference of marginal
means, ``c' beta``, with a Wald z test (``z = c' beta / sqrt(c' V c)``, ``V`` the REML plug-in covariance
of the fixed effects, ``(X' V_y^-1 X)^-1`` at the estimated variance components; the normal reference is
what MixedLM reports, and it is accurate for the intercepts-only model because a within-participant
contrast has hundreds of residual degrees of freedom; with ``random_method_effects`` a contrast has about
``(meshes - 1) (methods - 1)`` of them, 8 for the shipped study, and the normal reference is optimistic:
not corrected here).  The three pairwise
p-values are Holm-corrected.  The effect size is Westfall, Kenny & Judd's (2014) ``d`` for crossed
designs: the contrast over the square root of the sum of all variance components.

Omnibus tests: Wald chi-square tests of the factorial terms (method, level, direction and their
interactions) on the cell means, each with its degrees of freedom.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import stats

#: The paper's hypothesis: JND-modulated noise is less visible than uniform noise of the same MRMS.
MAIN_CONTRAST = ("jnd", "uniform")
METHOD_ORDER = ("jnd", "roughness", "uniform")


@dataclass(frozen=True)
class Contrast:
    """``first - second`` marginal means."""

    first: str
    second: str
    estimate: float
    se: float
    z: float
    p: float
    p_holm: float
    d: float
    ci_low: float
    ci_high: float

    @property
    def name(self) -> str:
        return f"{self.first} - {self.second}"

    def to_dict(self) -> dict:
        return {"contrast": self.name, "estimate": self.estimate, "se": self.se, "ci_low": self.ci_low,
                "ci_high": self.ci_high, "z": self.z, "p": self.p, "p_holm": self.p_holm, "d": self.d}


@dataclass(frozen=True)
class WaldTest:
    term: str
    chi2: float
    df: int
    p: float

    def to_dict(self) -> dict:
        return {"term": self.term, "chi2": self.chi2, "df": self.df, "p": self.p}


@dataclass(frozen=True)
class MixedModelResult:
    """What the report prints (``to_dict`` for the JSON)."""

    formula: str
    n_ratings: int
    n_participants: int
    n_references: int
    variances: dict
    fixed: pd.DataFrame = field(repr=False)
    marginal_means: pd.DataFrame = field(repr=False)
    tests: tuple[WaldTest, ...]
    contrasts: tuple[Contrast, ...]
    main: Contrast | None
    simple: tuple[dict, ...]
    converged: bool
    notes: tuple[str, ...]

    def to_dict(self) -> dict:
        return {"formula": self.formula, "method": "statsmodels MixedLM, REML", "n_ratings": self.n_ratings,
                "n_participants": self.n_participants, "n_references": self.n_references,
                "variances": self.variances, "converged": self.converged, "notes": list(self.notes),
                "fixed_effects": self.fixed.to_dict(orient="records"),
                "marginal_means": self.marginal_means.to_dict(orient="records"),
                "tests": [t.to_dict() for t in self.tests], "contrasts": [c.to_dict() for c in self.contrasts],
                "main_contrast": self.main.to_dict() if self.main else None, "simple_contrasts": list(self.simple)}


def holm(p_values) -> np.ndarray:
    """Holm's step-down adjusted p-values (Holm 1979): sorted ascending, ``p_(i) * (m - i + 1)``, made
    non-decreasing, capped at 1."""
    p = np.asarray(p_values, dtype=float)
    order = np.argsort(p, kind="stable")
    m = len(p)
    adj = np.maximum.accumulate(np.minimum(1.0, p[order] * (m - np.arange(m))))
    out = np.empty(m)
    out[order] = adj
    return out


def _ordered(values, preferred=()) -> list:
    present = list(dict.fromkeys(values))
    first = [v for v in preferred if v in present]
    return first + sorted((v for v in present if v not in first), key=str)


def _indicators(codes: np.ndarray, n: int) -> np.ndarray:
    z = np.zeros((len(codes), n))
    z[np.arange(len(codes)), codes] = 1.0
    return z


def _design(table: pd.DataFrame):
    """Fixed-effect design (cell means + sum-coded light), the factors and the cells."""
    factors = {"method": _ordered(table["noise_method"], METHOD_ORDER),
               "level": sorted(table["noise_level"].unique())}
    directions = _ordered(table["direction"], ("normal", "random"))
    if len(directions) > 1:
        factors["direction"] = directions
    columns = {"method": "noise_method", "level": "noise_level", "direction": "direction"}
    keys = list(zip(*(table[columns[f]] for f in factors)))
    cells = sorted(set(keys), key=lambda c: tuple(factors[f].index(v) for f, v in zip(factors, c)))
    index = {c: k for k, c in enumerate(cells)}
    x_cells = _indicators(np.array([index[k] for k in keys]), len(cells))
    names = ["cell[" + ", ".join(f"{f}={v:g}" if isinstance(v, float) else f"{f}={v}" for f, v in zip(factors, c)) + "]"
             for c in cells]
    lights = _ordered(table["light"], ("front", "top-left"))
    x = [x_cells]
    if len(lights) > 1:  # sum coding: light k -> +1 in column k, the last light -> -1 in every column
        codes = np.array([lights.index(v) for v in table["light"]])
        sc = np.zeros((len(codes), len(lights) - 1))
        for k in range(len(lights) - 1):
            sc[codes == k, k] = 1.0
        sc[codes == len(lights) - 1, :] = -1.0
        x.append(sc)
        names += [f"light[{v} - mean]" for v in lights[:-1]]
    return np.hstack(x), names, factors, cells, lights


def _vc_spec(table: pd.DataFrame, *, random_method_effects: bool):
    from statsmodels.regression.mixed_linear_model import VCSpec

    comps = []
    for name, key in (("participant", table["participant"]), ("reference", table["reference"])):
        if key.nunique() > 1:
            comps.append((name, key.astype(str)))
    if random_method_effects:
        for name in ("participant", "reference"):
            if table[name].nunique() > 1 and table["noise_method"].nunique() > 1:
                comps.append((f"{name}:method", table[name].astype(str) + ":" + table["noise_method"].astype(str)))
    names, colnames, mats = [], [], []
    for name, key in comps:
        levels = sorted(key.unique())
        codes = pd.Categorical(key, categories=levels).codes
        names.append(name)
        colnames.append([[f"{name}[{v}]" for v in levels]])
        mats.append([_indicators(codes, len(levels))])
    return VCSpec(names, colnames, mats), names


def _kron_rows(mats) -> np.ndarray:
    out = np.ones((1, 1))
    for m in mats:
        out = np.kron(out, m)
    return out


def _contrast_matrix(k: int) -> np.ndarray:
    """(k-1, k): level j minus level 0."""
    c = np.zeros((k - 1, k))
    c[:, 0] = -1.0
    c[np.arange(k - 1), np.arange(1, k)] = 1.0
    return c


def _wald(lmat: np.ndarray, beta: np.ndarray, cov: np.ndarray) -> tuple[float, int, float]:
    est = lmat @ beta
    v = lmat @ cov @ lmat.T
    df = int(np.linalg.matrix_rank(v))
    chi2 = float(est @ np.linalg.pinv(v) @ est)
    return chi2, df, float(stats.chi2.sf(chi2, df))


def fit_mixed_model(table: pd.DataFrame, *, random_method_effects: bool = False, column: str = "score",
                    level: float = 0.95) -> MixedModelResult:
    """Fit the model of the module docstring to a rating table (columns ``participant``, ``reference``,
    ``noise_method``, ``noise_level``, ``direction``, ``light`` and ``column``).

    Raises
    ------
    ValueError
        Fewer than 2 methods, or a method without every level x direction cell of the others.
    """
    t = table.reset_index(drop=True)
    x, names, factors, cells, lights = _design(t)
    if len(factors["method"]) < 2:
        raise ValueError(f"the mixed model needs at least 2 noise methods (the data has {factors['method']})")
    vc, vc_names = _vc_spec(t, random_method_effects=random_method_effects)
    notes = []
    grid = list(itertools.product(*factors.values()))
    complete = set(grid) == set(cells)
    if not complete:
        missing = [c for c in grid if c not in set(cells)]
        notes.append(f"{len(missing)} method x level x direction cells have no rating (first: {missing[0]}); "
                     "the factorial tests are left out and a contrast uses the cells both methods have")
    y = t[column].to_numpy(dtype=float)
    res, vcomp = _best_reml(y, x, vc, vc_names, notes)
    beta = np.asarray(res.fe_params, dtype=float)
    cov = _fixed_covariance(x, [m[0] for m in vc.mats], [vcomp[n] for n in vc_names], float(res.scale))
    for name in vc_names:
        if vcomp[name] <= 1e-8 * max(res.scale, 1e-12):
            notes.append(f"the {name} variance is estimated at 0 (on the boundary)")
    variances = {**vcomp, "residual": float(res.scale)}
    total_sd = math.sqrt(sum(max(v, 0.0) for v in variances.values()))
    zq = stats.norm.ppf(0.5 + level / 2)
    fixed = pd.DataFrame({"name": names, "estimate": beta, "se": np.sqrt(np.diag(cov))})

    means = _CellMeans(cells, beta, cov)
    methods = factors["method"]
    marginal = pd.DataFrame([means.marginal_mean(m, means.common(*methods) or means.common(m)) for m in methods])
    contrasts = _pairwise_contrasts(means, methods, total_sd=total_sd, zq=zq)
    main = next((c for c in contrasts if (c.first, c.second) == MAIN_CONTRAST), None)
    tests = _factorial_tests(means, factors, grid) if complete else []
    simple = _simple_contrasts(means, factors, zq=zq)

    terms = " x ".join(f if f != "method" else "noise method" for f in factors)
    formula = (f"score ~ {terms}" + (" + light" if len(lights) > 1 else "") + " + (1 | participant) + (1 | reference)"
               + (" + (1 | participant:method) + (1 | reference:method)" if random_method_effects else ""))
    return MixedModelResult(formula, len(t), int(t["participant"].nunique()), int(t["reference"].nunique()),
                            variances, fixed, marginal, tuple(tests), contrasts, main, tuple(simple),
                            bool(res.converged), tuple(notes))


#: A variance component below this fraction of the residual variance is also tried at 0 (:func:`_best_reml`).
BOUNDARY_TRY = 0.02


def _best_reml(y: np.ndarray, x: np.ndarray, vc, names: list, notes: list):
    """The REML fit, and its variance components by name; a component near 0 is also tried at 0.

    MixedLM's optimisers can stop short of the optimum when a variance belongs on its boundary (a review found
    a participant variance of 0.00105 with the mesh variance 0.150 where the REML optimum is 0 and 0.040, the
    ANOVA estimate; REML log-likelihood 1.7 lower).  So each component below :data:`BOUNDARY_TRY` of the
    residual variance is dropped in turn and the model refitted; a refit with a higher REML log-likelihood
    (comparable: the fixed effects are the same) is kept, with that component at 0, until none is better.
    """
    from statsmodels.regression.mixed_linear_model import VCSpec

    res = _fit_best(y, x, vc, notes)
    vcomp = dict(zip(names, np.asarray(res.vcomp, dtype=float).tolist()))
    kept = list(names)
    improved = True
    while improved and len(kept) > 1:
        improved = False
        for name in [n for n in kept if vcomp[n] < BOUNDARY_TRY * res.scale]:
            rest = [n for n in kept if n != name]
            idx = [names.index(n) for n in rest]
            sub = VCSpec(rest, [vc.colnames[i] for i in idx], [vc.mats[i] for i in idx])
            trial = _fit_best(y, x, sub, [])
            if trial.converged and trial.llf > res.llf + 1e-9:
                res, kept, improved = trial, rest, True
                vcomp = {n: 0.0 for n in names}
                vcomp.update(zip(rest, np.asarray(trial.vcomp, dtype=float).tolist()))
                break
    return res, vcomp


def _fit_best(y: np.ndarray, x: np.ndarray, vc, notes: list):
    """The better (higher REML log-likelihood) of two fits: lbfgs (then bfgs, then powell where it fails) and bfgs
    alone.  lbfgs alone can converge far from the optimum: on one review case a mesh variance of 7.28 where bfgs,
    powell and Nelder-Mead all find 0.040 (REML log-likelihood -1264.74 against -1256.41)."""
    first = _fit_reml(y, x, vc, notes)
    second = _fit_reml(y, x, vc, [], methods=("bfgs",))
    return second if second.converged and second.llf > first.llf + 1e-9 else first


def _fixed_covariance(x: np.ndarray, mats: list, variances: list, scale: float) -> np.ndarray:
    """The REML plug-in covariance of the fixed effects, ``(X' V^-1 X)^-1`` with ``V = sum_k s_k Z_k Z_k' +
    scale I`` at the estimated variance components (Searle, Casella & McCulloch 1992, ch. 6).

    Not ``MixedLM``'s ``cov_params()``: that inverts the Hessian of the likelihood in all parameters at once,
    which is singular when a variance component sits on its boundary at 0 (with ``--zscore`` the participant
    variance is 0 by construction): a review measured marginal-mean SEs of 1.3e6 for 0.152 there, and the three
    pairwise SEs of a balanced design 0.0462, 0.0456 and 0.0435 for 0.0416 each.  Away from the boundary the two
    agree (``tests/test_ratings_model.py``).  ``V^-1`` through Woodbury's identity, with the components of
    positive variance only (those at 0 add nothing to ``V``): a q x q system, q the number of random levels.
    """
    xtx = x.T @ x
    kept = [(z, v) for z, v in zip(mats, variances) if v > 0]
    if not kept:
        return scale * np.linalg.inv(xtx)
    z = np.hstack([np.asarray(m, dtype=float) for m, _ in kept])
    d = np.concatenate([np.full(np.shape(m)[1], v) for m, v in kept])
    a = np.diag(scale / d) + z.T @ z
    zx = z.T @ x
    xtvx = (xtx - zx.T @ np.linalg.solve(a, zx)) / scale
    return np.linalg.inv(xtvx)


def _fit_reml(y: np.ndarray, x: np.ndarray, vc: dict, notes: list, *, methods=("lbfgs", "bfgs", "powell")):
    """The REML fit of one group of crossed variance components (``methods`` in turn: lbfgs, then bfgs, then powell).

    The optimisers' warnings become ``notes`` (appended to, each once): numpy's numerical warnings
    inside the line searches are only counted (and noted if the fit did not converge), and an earlier
    optimiser's failure is dropped when the last one converged.
    """
    from statsmodels.regression.mixed_linear_model import MixedLM
    from statsmodels.tools.sm_exceptions import ConvergenceWarning

    model = MixedLM(y, x, groups=np.zeros(len(y)), exog_re=np.zeros((len(y), 0)), exog_vc=vc)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = model.fit(reml=True, method=list(methods))
    numeric = 0
    for w in caught:
        if issubclass(w.category, RuntimeWarning) and not issubclass(w.category, ConvergenceWarning):
            numeric += 1  # numpy's overflow/divide warnings inside the optimiser's line searches
            continue
        text = str(w.message).splitlines()[0]
        if res.converged and text.startswith(("Maximum Likelihood optimization failed", "Retrying MixedLM")):
            continue  # an earlier optimiser failed, the last one converged
        if text not in notes:
            notes.append(text)
    if numeric and not res.converged:
        notes.append(f"{numeric} numerical warnings in the optimiser")
    return res


class _CellMeans:
    """Linear combinations of the cell-mean coefficients ``beta`` (covariance ``cov``): a method's mean
    over given level(, direction) cells, and the estimate and standard error of ``c' beta``."""

    def __init__(self, cells: list, beta: np.ndarray, cov: np.ndarray) -> None:
        self.cells, self.beta, self.cov = cells, beta, cov
        self.index = {c: k for k, c in enumerate(cells)}
        self.inner = [c[1:] for c in cells]  # level(, direction) of each cell

    def row(self, method, common) -> np.ndarray:
        """The weights of ``method``'s mean over the ``common`` cells (equal weights)."""
        row = np.zeros(len(self.beta))
        for rest in common:
            row[self.index[(method, *rest)]] = 1.0 / len(common)
        return row

    def common(self, *methods) -> list:
        """The level(, direction) cells every one of ``methods`` has, in the design's order."""
        sets = [{c[1:] for c in self.cells if c[0] == m} for m in methods]
        return sorted(set.intersection(*sets), key=lambda r: self.inner.index(r))

    def estimate(self, c: np.ndarray) -> tuple[float, float]:
        """``(c' beta, sqrt(c' V c))``."""
        return float(c @ self.beta), float(math.sqrt(c @ self.cov @ c))

    def marginal_mean(self, method, common) -> dict:
        mean, se = self.estimate(self.row(method, common))
        return {"method": method, "mean": mean, "se": se}

    def difference(self, a, b, common) -> tuple[float, float]:
        """The estimate and standard error of ``a - b`` over the ``common`` cells."""
        return self.estimate(self.row(a, common) - self.row(b, common))


def _pairwise_contrasts(means: _CellMeans, methods, *, total_sd: float, zq: float) -> tuple:
    """Every pair of methods (``jnd - uniform`` in that order), Wald z tests, Holm-corrected."""
    pairs = [(a, b) for a, b in itertools.combinations(methods, 2)]
    pairs = [(a, b) if (a, b) != MAIN_CONTRAST[::-1] else MAIN_CONTRAST for a, b in pairs]  # jnd - uniform, always
    raw = []
    for a, b in pairs:
        common = means.common(a, b)
        if not common:
            raise ValueError(f"methods {a!r} and {b!r} share no level x direction cell: they cannot be compared")
        est, se = means.difference(a, b, common)
        z = est / se
        raw.append((a, b, est, se, z, float(2 * stats.norm.sf(abs(z)))))
    adjusted = holm([r[5] for r in raw])
    return tuple(Contrast(a, b, est, se, z, p, float(ph), est / total_sd, est - zq * se, est + zq * se)
                 for (a, b, est, se, z, p), ph in zip(raw, adjusted))


def _factorial_tests(means: _CellMeans, factors: dict, grid: list) -> list:
    """Wald chi-square tests of every factorial term (method, level, direction, interactions) on the cell means."""
    tests = []
    sizes = [len(v) for v in factors.values()]
    for r in range(1, len(sizes) + 1):
        for term in itertools.combinations(range(len(sizes)), r):
            parts = [_contrast_matrix(k) if i in term else np.full((1, k), 1.0 / k) for i, k in enumerate(sizes)]
            if any(p.shape[0] == 0 for p in parts):
                continue
            lcell = _kron_rows(parts)
            lmat = np.zeros((lcell.shape[0], len(means.beta)))
            for j, cell in enumerate(grid):
                lmat[:, means.index[cell]] = lcell[:, j]
            chi2, df, p = _wald(lmat, means.beta, means.cov)
            tests.append(WaldTest(" x ".join(list(factors)[i] for i in term), chi2, df, p))
    return tests


def _simple_contrasts(means: _CellMeans, factors: dict, *, zq: float) -> list:
    """The main contrast (``jnd - uniform``) at each noise level, when both methods are in the data."""
    a, b = MAIN_CONTRAST
    if a not in factors["method"] or b not in factors["method"]:
        return []
    simple = []
    for lv in factors["level"]:
        common = [r for r in means.common(a, b) if r[0] == lv]
        if not common:
            continue
        est, se = means.difference(a, b, common)
        simple.append({"contrast": f"{a} - {b}", "level": float(lv), "estimate": est, "se": se,
                       "ci_low": est - zq * se, "ci_high": est + zq * se,
                       "p": float(2 * stats.norm.sf(abs(est / se)))})
    return simple


def _p(p: float) -> str:
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def model_report(result: MixedModelResult) -> list[str]:
    """A short readable report, one string per line."""
    v = result.variances
    lines = [f"Mixed model (statsmodels MixedLM, REML): {result.formula}",
             f"  {result.n_ratings} ratings, {result.n_participants} participants, {result.n_references} reference "
             "meshes; variance " + ", ".join(f"{k} {val:.3g}" for k, val in v.items())]
    if result.tests:
        lines.append("  Wald tests: " + "; ".join(f"{t.term} chi2({t.df}) = {t.chi2:.2f}, p {_p(t.p)}"
                                                for t in result.tests))
    lines.append("  Methods, marginal means over level x direction: "
                 + ", ".join(f"{r.method} {r.mean:.2f} ± {r.se:.2f}" for r in result.marginal_means.itertuples()))
    lines.append(f"  Pairwise contrasts (score points, 95 % CI, Wald z, Holm over {len(result.contrasts)}, "
                 "d = contrast / total SD):")
    for c in result.contrasts:
        lines.append(f"    {c.name:<20s} {c.estimate:+.3f} [{c.ci_low:+.3f}, {c.ci_high:+.3f}]  z = {c.z:+.2f}  "
                     f"p {_p(c.p)}  p_holm {_p(c.p_holm)}  d = {c.d:+.2f}")
    m = result.main
    if m is not None:
        verdict = ("JND noise rated less visible than uniform noise" if m.estimate < 0 else
                   "JND noise rated more visible than uniform noise")
        sig = "significant" if m.p_holm < 0.05 else "not significant"
        lines.append(f"  The paper's hypothesis (jnd - uniform < 0): {verdict}, {m.estimate:+.3f} points, "
                     f"{sig} at 5 % (Holm p {_p(m.p_holm)}).")
        for s in result.simple:
            lines.append(f"    at level {s['level']:g}: {s['estimate']:+.3f} "
                         f"[{s['ci_low']:+.3f}, {s['ci_high']:+.3f}], "
                         f"p {_p(s['p'])}")
    for note in result.notes:
        lines.append(f"  note: {note}")
    return lines
