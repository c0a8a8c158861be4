"""Statistics of the emulated study (paper Sec. 6), pure functions on the per-trial table.

Input: the study's trials (``trials.csv`` rows: dicts with ``subject``, ``condition`` and measure
columns; values may be numbers, ``None`` or CSV strings, ``''``/``'nan'`` meaning "not measured").
Per measure (each measure is one location: on path, off path, or the whole trial):

- normality per condition: Lilliefors' test (``statsmodels.stats.diagnostic.lilliefors``, the
  Kolmogorov-Smirnov statistic against N(mean, sd) with mean and sd estimated from the data, and p
  from Lilliefors' table, so it does not overstate normality as a plain KS test with estimated
  parameters would; the table clips p to [0.001, 0.2]), on the standardised values;
- Friedman's test across the conditions (``scipy.stats.friedmanchisquare``) on the subjects with a
  finite value in every condition; the others are dropped and counted;
- post-hoc Wilcoxon signed-rank tests for every pair of conditions on the same subjects
  (``scipy.stats.wilcoxon``, zero_method='wilcox', method='auto': exact for n <= 50 without
  ties/zeros, exhaustive permutations for n <= 13 with them), Holm-corrected across the pairs of
  that measure (``statsmodels.stats.multitest.multipletests(method='holm')``), effect size
  r = Z/sqrt(N);
- TOST similarity tests for selected pairs as the paper's R ``equivalence::rtost``: Yuen's paired
  test on 20 % trimmed means with winsorized variances (``tost_pair``, by hand on scipy's
  ``trim_mean`` and ``mstats.winsorize``), Holm-corrected across the selected pairs of that measure.

Fig. 10: DTW distances between Ha's PD12 series and each DD variant's, per subject; a one-way
repeated-measures ANOVA (``statsmodels.stats.anova.AnovaRM``) and Holm-corrected paired t-tests
(``scipy.stats.ttest_rel``). Then the verdicts on H1-H3, from these numbers only.

Written by hand here (no library does exactly this): r = Z/sqrt(N) (one line; Z is scipy's
normal-approximation z of the Wilcoxon statistic); Yuen's paired test and the robust TOST on it; the
TOST margin from the pair's pooled SD; the verdict rules of H1-H3. ``run_all`` returns plain JSON (NaN as ``None``).
"""

from __future__ import annotations

import gc
import math
import warnings
from itertools import combinations
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np
from scipy import stats as sps
from statsmodels.stats.diagnostic import lilliefors
from statsmodels.stats.multitest import multipletests

from services.common.conditions import CONDITIONS, DD_CONDITIONS

MEASURES = (
    "rms_on_path_m",
    "rms_off_path_m",
    "internal_force_on_N",
    "internal_force_off_N",
    "pd_diff_on",
    "pd_diff_off",
    "map_effort_W",
)

# The measure families of the paper's Tables 1-4 and their columns per location.
FAMILIES = {
    "tracking_error": {"on": "rms_on_path_m", "off": "rms_off_path_m"},
    "internal_force": {"on": "internal_force_on_N", "off": "internal_force_off_N"},
    "pd_diff": {"on": "pd_diff_on", "off": "pd_diff_off"},
    "effort": {"all": "map_effort_W"},
}

# H2: the predicted orderings, smallest first.
ORDERINGS = {
    "tracking_error": ("Tk", "nP", "In"),
    "internal_force": ("In", "nP", "Tk"),
    "pd_diff": ("In", "nP", "Tk"),
    "effort": ("In", "nP", "Tk"),
}

# H3: Ha against each DD variant.
TOST_PAIRS = tuple(("Ha", c) for c in DD_CONDITIONS)

DtwFn = Callable[[np.ndarray, np.ndarray], float]


# ---------------------------------------------------------------- table handling

def to_float(value) -> float:
    """A cell as float; ``None``, ``''`` and non-finite values are NaN ("not measured")."""
    if value is None:
        return math.nan
    if isinstance(value, str):
        text = value.strip()
        if not text:
            return math.nan
        value = float(text)
    out = float(value)
    return out if math.isfinite(out) else math.nan


def _subject_key(subject) -> str:
    return str(subject)


def _subject_order(key: str):
    return (0, int(key), key) if key.lstrip("-").isdigit() else (1, 0, key)


def family_of(measure: str) -> str:
    for family, columns in FAMILIES.items():
        if measure in columns.values():
            return family
    return measure


def location_of(measure: str) -> str:
    """'on', 'off' or 'all' (not split), from the family table or the name's tokens."""
    for columns in FAMILIES.values():
        for location, column in columns.items():
            if column == measure:
                return location
    tokens = measure.split("_")
    return "on" if "on" in tokens else "off" if "off" in tokens else "all"


def subject_table(rows: Iterable[Mapping], measure: str, conditions: Sequence[str] = CONDITIONS):
    """``{subject: {condition: value}}`` of finite values; repeated trials of a cell are averaged."""
    cells: dict[str, dict[str, list[float]]] = {}
    for row in rows:
        condition = row.get("condition")
        if condition not in conditions:
            continue
        subject = _subject_key(row.get("subject"))
        value = to_float(row.get(measure))
        cell = cells.setdefault(subject, {}).setdefault(condition, [])
        if not math.isnan(value):
            cell.append(value)
    return {
        s: {c: float(np.mean(v)) for c, v in by_c.items() if v}
        for s, by_c in sorted(cells.items(), key=lambda kv: _subject_order(kv[0]))
    }


def complete_matrix(table: Mapping[str, Mapping[str, float]], conditions: Sequence[str]):
    """``(subjects, matrix[n_subjects, n_conditions], dropped_subjects)`` on complete subjects."""
    kept = [s for s, by_c in table.items() if all(c in by_c for c in conditions)]
    dropped = [s for s in table if s not in kept]
    matrix = np.array([[table[s][c] for c in conditions] for s in kept], dtype=float)
    return kept, matrix.reshape(len(kept), len(conditions)), dropped


# ---------------------------------------------------------------- single tests

def _quiet(fn, *args, **kwargs):
    """Run a scipy/statsmodels call whose degenerate inputs (ties, zero variance) only warn."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def _finite_or_none(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def describe(values) -> dict:
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"n": 0, "median": None, "mean": None, "sd": None, "q1": None, "q3": None}
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {
        "n": int(v.size),
        "median": float(med),
        "mean": float(np.mean(v)),
        "sd": float(np.std(v, ddof=1)) if v.size > 1 else None,
        "q1": float(q1),
        "q3": float(q3),
    }


def normality(values, alpha: float = 0.05) -> dict:
    """Lilliefors' KS test for normality on standardised values (mean and sd estimated)."""
    v = np.asarray(values, dtype=float)
    out = {"test": "lilliefors", "n": int(v.size), "statistic": None, "p": None, "normal": None}
    if v.size < 4:
        return {**out, "note": "fewer than 4 values"}
    sd = float(np.std(v, ddof=1))
    if not sd > 0:
        return {**out, "note": "constant values"}
    statistic, p = _quiet(lilliefors, (v - v.mean()) / sd, dist="norm", pvalmethod="table")
    return {**out, "statistic": float(statistic), "p": float(p), "normal": bool(p >= alpha)}


def friedman(matrix: np.ndarray) -> dict:
    """Friedman's chi-square across the columns (conditions) of a complete subjects x conditions matrix."""
    n, k = matrix.shape
    out = {"test": "friedman", "n": int(n), "k": int(k), "df": int(k - 1), "statistic": None, "p": None}
    if k < 3 or n < 2:
        return {**out, "note": "needs >= 3 conditions and >= 2 complete subjects"}
    res = _quiet(sps.friedmanchisquare, *matrix.T)
    statistic, p = _finite_or_none(res.statistic), _finite_or_none(res.pvalue)
    note = {} if p is not None else {"note": "undefined: every subject ties every condition"}
    return {**out, "statistic": statistic, "p": p, **note}


def wilcoxon_pair(x, y, r_n: str = "observations") -> dict:
    """Wilcoxon signed-rank test of paired ``x`` vs ``y`` with r = Z/sqrt(N).

    p: two-sided, ``scipy.stats.wilcoxon(method='auto', zero_method='wilcox')``. Z: the signed
    normal approximation of the same statistic (``method='asymptotic'``, one-sided 'greater' so
    scipy keeps its sign, no continuity correction): Z > 0 when ``x`` tends to exceed ``y``.
    N: ``r_n='observations'`` (default) uses N = 2 x pairs (all observations of both conditions,
    the convention r = Z/sqrt(N_total)); ``r_n='pairs'`` uses N = pairs. Hand-written: r itself.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n_pairs = int(x.size)
    big_n = 2 * n_pairs if r_n == "observations" else n_pairs
    out = {"n_pairs": n_pairs, "N": big_n, "statistic": None, "z": None, "r": None, "p": None}
    d = x - y
    if n_pairs == 0:
        return {**out, "note": "no pairs"}
    if np.all(d == 0):
        # No signed rank at all: no evidence of a difference, and no effect.
        return {**out, "statistic": 0.0, "z": 0.0, "r": 0.0, "p": 1.0, "note": "all differences zero"}
    res = _quiet(sps.wilcoxon, x, y, zero_method="wilcox", method="auto")
    signed = _quiet(
        sps.wilcoxon, x, y, zero_method="wilcox", method="asymptotic", alternative="greater", correction=False
    )
    z = _finite_or_none(signed.zstatistic)
    r = z / math.sqrt(big_n) if z is not None else None
    return {**out, "statistic": _finite_or_none(res.statistic), "z": z, "r": r, "p": _finite_or_none(res.pvalue)}


def holm(pvalues: Sequence[float | None], alpha: float = 0.05) -> list[float | None]:
    """Holm-Bonferroni corrected p-values (multipletests); ``None`` entries stay ``None`` and are not counted."""
    idx = [i for i, p in enumerate(pvalues) if p is not None]
    out: list[float | None] = [None] * len(pvalues)
    if idx:
        # statsmodels' Holm branch runs gc.collect() on every call (~0.1 s once scipy, pandas and
        # matplotlib are loaded); a frozen heap makes that collection nearly free.
        owns_freeze = gc.get_freeze_count() == 0
        if owns_freeze:
            gc.freeze()
        try:
            _, corrected, _, _ = multipletests([pvalues[i] for i in idx], alpha=alpha, method="holm")
        finally:
            if owns_freeze:
                gc.unfreeze()
        for i, p in zip(idx, corrected):
            out[i] = float(p)
    return out


def posthoc_wilcoxon(matrix: np.ndarray, conditions: Sequence[str], alpha: float = 0.05,
                     r_n: str = "observations") -> list[dict]:
    """Every pair of conditions, Holm-corrected across the pairs."""
    pairs = []
    for i, j in combinations(range(len(conditions)), 2):
        pairs.append({"a": conditions[i], "b": conditions[j], **wilcoxon_pair(matrix[:, i], matrix[:, j], r_n)})
    for pair, p_holm in zip(pairs, holm([p["p"] for p in pairs], alpha)):
        pair["p_holm"] = p_holm
        pair["significant"] = p_holm is not None and p_holm < alpha
    return pairs


def tost_margin_for(x, y, margin_sd: float) -> float:
    """Hand-written default margin: ``margin_sd`` x the pooled SD sqrt((sd_x^2 + sd_y^2)/2)."""
    if len(x) < 2:
        return math.nan
    return margin_sd * math.sqrt((np.var(x, ddof=1) + np.var(y, ddof=1)) / 2.0)


def yuen_paired(x, y, trim: float = 0.2) -> dict:
    """Yuen's test for two dependent samples (Yuen 1974; Wilcox's ``yuend``): the difference of the
    ``trim``-trimmed means, its standard error from the winsorized variances and covariance,
    ``df = h - 1`` with ``h = n - 2 floor(trim n)`` the pairs left after trimming. Written by hand:
    scipy has the independent-samples Yuen test (``ttest_ind(trim=)``) only. ``trim=0`` is the
    ordinary paired t-test."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = x.size
    g = int(math.floor(trim * n))
    h = n - 2 * g
    wx = np.asarray(sps.mstats.winsorize(x, limits=(trim, trim)), dtype=float) if g else x
    wy = np.asarray(sps.mstats.winsorize(y, limits=(trim, trim)), dtype=float) if g else y
    # (n - 1) x the winsorized (co)variances: the sums of squares of Yuen's standard error
    ssx, ssy = np.var(wx, ddof=1) * (n - 1), np.var(wy, ddof=1) * (n - 1)
    sxy = np.cov(wx, wy, ddof=1)[0, 1] * (n - 1)
    se = math.sqrt(max(ssx + ssy - 2.0 * sxy, 0.0) / (h * (h - 1)))
    diff = float(sps.trim_mean(x, trim) - sps.trim_mean(y, trim))
    return {"diff": diff, "se": se, "df": h - 1, "h": h}


def tost_pair(x, y, epsilon: float, trim: float = 0.2, alpha: float = 0.05) -> dict:
    """Robust paired TOST as R's ``equivalence::rtost(x, y, paired = TRUE, tr = trim)``, which the
    paper used: Yuen's dependent-samples test (``yuen_paired``) in place of the t-test, H0
    |diff| >= epsilon, p = P(T_df > (epsilon - |diff|) / se) (rtost's p-value), equivalence when
    rejected; also the 1 - 2 alpha interval of the difference. ``trim=0``: the classical paired TOST
    (``statsmodels ttost_paired`` gives the same p; the tests check it)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    out = {"n_pairs": int(x.size), "epsilon": _finite_or_none(epsilon) if x.size else None, "trim": trim,
           "mean_diff": None, "se": None, "df": None, "p": None, "ci": None}
    if x.size < 2 or x.size - 2 * math.floor(trim * x.size) < 2 or not (math.isfinite(epsilon) and epsilon > 0):
        return {**out, "note": "needs >= 2 pairs left after trimming and a margin > 0"}
    yuen = yuen_paired(x, y, trim)
    diff, se, df = yuen["diff"], yuen["se"], yuen["df"]
    if se == 0.0:  # identical differences: equivalent exactly when they are inside the margin
        p = 0.0 if abs(diff) < epsilon else 1.0
        ci = [diff, diff]
    else:
        p = float(sps.t.sf((epsilon - abs(diff)) / se, df))
        half = float(sps.t.ppf(1.0 - alpha, df)) * se
        ci = [diff - half, diff + half]
    return {**out, "mean_diff": diff, "se": se, "df": df, "p": _finite_or_none(p), "ci": ci}


# ---------------------------------------------------------------- one measure

def analyse_measure(rows, measure: str, conditions: Sequence[str] = CONDITIONS, alpha: float = 0.05,
                    tost_pairs: Sequence[tuple[str, str]] = TOST_PAIRS, tost_margin=None,
                    tost_margin_sd: float = 0.5, r_n: str = "observations", tost_trim: float = 0.2) -> dict:
    """Descriptives, normality, Friedman, post-hoc Wilcoxon and TOST for one measure."""
    table = subject_table(rows, measure, conditions)
    subjects, matrix, dropped = complete_matrix(table, conditions)
    per_condition = {c: [by_c[c] for by_c in table.values() if c in by_c] for c in conditions}
    col = {c: matrix[:, i] for i, c in enumerate(conditions)}
    tost = []
    for a, b in tost_pairs:
        if a not in col or b not in col:
            continue
        if tost_margin is None:
            eps, rule = tost_margin_for(col[a], col[b], tost_margin_sd), f"{tost_margin_sd} x pooled SD"
        else:
            eps = float(tost_margin[measure] if isinstance(tost_margin, Mapping) else tost_margin)
            rule = "given"
        tost.append({"a": a, "b": b, "margin_rule": rule, **tost_pair(col[a], col[b], eps, tost_trim, alpha)})
    for t, p_holm in zip(tost, holm([t["p"] for t in tost], alpha)):
        t["p_holm"] = p_holm
        t["equivalent"] = p_holm is not None and p_holm < alpha
    return {
        "measure": measure,
        "family": family_of(measure),
        "location": location_of(measure),
        "n_subjects": len(table),
        "n_complete": len(subjects),
        "subjects_complete": subjects,
        "dropped_subjects": dropped,
        # Summaries on the complete subjects: the ones every test below is computed on.
        "descriptives": {c: describe(col[c]) for c in conditions},
        "descriptives_all": {c: describe(per_condition[c]) for c in conditions},
        "normality": {c: normality(per_condition[c], alpha) for c in conditions},
        "friedman": friedman(matrix),
        "posthoc": posthoc_wilcoxon(matrix, conditions, alpha, r_n),
        "tost": tost,
    }


# ---------------------------------------------------------------- Fig. 10: DTW

def default_dtw(a: np.ndarray, b: np.ndarray) -> float:
    from dtaidistance import dtw

    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    d = float(dtw.distance_fast(a, b))
    # distance_fast (dtaidistance 2.5) returns inf when one series has a single sample; the
    # pure-Python distance does not.
    return d if math.isfinite(d) else float(dtw.distance(a, b))


def pd12_series_from_rows(rows: Iterable[Mapping], column: str = "pd12_series_10hz") -> dict:
    """``{subject: {condition: series}}`` from per-trial rows that carry the PD12 series (last trial wins)."""
    out: dict[str, dict] = {}
    for row in rows:
        series = row.get(column)
        if series is not None and not isinstance(series, str):
            out.setdefault(_subject_key(row.get("subject")), {})[row.get("condition")] = series
    return out


def _clean_series(series) -> tuple[np.ndarray, int]:
    s = np.asarray(series if series is not None else [], dtype=float).ravel()
    finite = np.isfinite(s)
    return s[finite], int(s.size - finite.sum())


def dtw_analysis(pd12_series: Mapping, alpha: float = 0.05, reference: str = "Ha",
                 variants: Sequence[str] = DD_CONDITIONS, dtw: DtwFn | None = None) -> dict:
    """DTW distance of each variant's PD12 series to the reference's, per subject; AnovaRM + paired t.

    Non-finite samples (PD undefined where f_sum = 0) are removed from a series before DTW, which
    aligns series of unequal length anyway; a subject lacking a non-empty series for the reference
    or any variant is dropped and counted.
    """
    dtw = dtw or default_dtw
    distances: dict[str, dict[str, float]] = {}
    dropped, removed = [], 0
    by_subject = {_subject_key(s): by_c for s, by_c in pd12_series.items()}
    for subject in sorted(by_subject, key=_subject_order):
        by_c = by_subject[subject] or {}
        cleaned = {}
        for c in (reference, *variants):
            s, n_bad = _clean_series(by_c.get(c))
            removed += n_bad
            cleaned[c] = s
        if any(cleaned[c].size == 0 for c in (reference, *variants)):
            dropped.append(subject)
            continue
        d = {c: float(dtw(cleaned[reference], cleaned[c])) for c in variants}
        if all(math.isfinite(v) for v in d.values()):
            distances[subject] = d
        else:
            dropped.append(subject)
    subjects = list(distances)
    matrix = np.array([[distances[s][c] for c in variants] for s in subjects]).reshape(len(subjects), len(variants))
    posthoc = []
    for i, j in combinations(range(len(variants)), 2):
        entry = {"a": variants[i], "b": variants[j], "n_pairs": len(subjects), "statistic": None, "p": None}
        if len(subjects) >= 2:
            res = _quiet(sps.ttest_rel, matrix[:, i], matrix[:, j])
            entry.update(statistic=_finite_or_none(res.statistic), p=_finite_or_none(res.pvalue),
                         df=_finite_or_none(res.df))
        posthoc.append(entry)
    for entry, p_holm in zip(posthoc, holm([e["p"] for e in posthoc], alpha)):
        entry["p_holm"] = p_holm
        entry["significant"] = p_holm is not None and p_holm < alpha
    return {
        "reference": reference,
        "variants": list(variants),
        "n_subjects": len(subjects) + len(dropped),
        "n_complete": len(subjects),
        "dropped_subjects": dropped,
        "nonfinite_samples_removed": removed,
        "distances": distances,
        "descriptives": {c: describe(matrix[:, i]) for i, c in enumerate(variants)},
        "anova": anova_rm(distances, variants),
        "posthoc": posthoc,
    }


def anova_rm(distances: Mapping[str, Mapping[str, float]], variants: Sequence[str]) -> dict:
    """One-way repeated-measures ANOVA (``AnovaRM``), condition as the within factor."""
    import pandas as pd
    from statsmodels.stats.anova import AnovaRM

    out = {"test": "AnovaRM", "n": len(distances), "F": None, "df_num": None, "df_den": None, "p": None}
    if len(distances) < 2 or len(variants) < 2:
        return {**out, "note": "needs >= 2 complete subjects and >= 2 conditions"}
    frame = pd.DataFrame([{"subject": s, "condition": c, "distance": d[c]}
                          for s, d in distances.items() for c in variants])
    try:
        table = _quiet(lambda: AnovaRM(frame, "distance", "subject", within=["condition"]).fit().anova_table)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return {**out, "note": f"AnovaRM failed: {exc}"}
    row = table.loc["condition"]
    return {**out, "F": _finite_or_none(row["F Value"]), "df_num": _finite_or_none(row["Num DF"]),
            "df_den": _finite_or_none(row["Den DF"]), "p": _finite_or_none(row["Pr > F"])}


# ---------------------------------------------------------------- verdicts

def _combine(verdicts: Sequence[str]) -> str:
    tested = [v for v in verdicts if v != "not testable"]
    if not tested:
        return "not testable"
    if all(v == "supported" for v in tested):
        return "supported"
    if all(v == "not supported" for v in tested):
        return "not supported"
    return "partly"


def relation(result: Mapping, a: str, b: str, alpha: float) -> dict:
    """How ``a`` compares with ``b`` in one measure: medians, Holm p, direction, significance.

    Significant means the Friedman test is significant and the Holm-corrected Wilcoxon p < alpha
    (post-hoc differences are only read after a significant omnibus test). Direction is the sign
    of the Wilcoxon Z oriented as a vs b.
    """
    entry = next((p for p in result["posthoc"] if {p["a"], p["b"]} == {a, b}), None)
    med_a = result["descriptives"].get(a, {}).get("median")
    med_b = result["descriptives"].get(b, {}).get("median")
    out = {"a": a, "b": b, "median_a": med_a, "median_b": med_b, "p_holm": None, "z": None,
           "direction": None, "significant": False}
    if entry is None or entry["p_holm"] is None:
        return out
    z = entry["z"] if entry["a"] == a else (-entry["z"] if entry["z"] is not None else None)
    omnibus = result["friedman"]["p"] is not None and result["friedman"]["p"] < alpha
    direction = None if not z else ("<" if z < 0 else ">")
    return {**out, "p_holm": entry["p_holm"], "z": z, "direction": direction,
            "significant": bool(omnibus and entry["significant"] and direction is not None)}


def _fmt(x, digits=3) -> str:
    return "n/a" if x is None else f"{x:.{digits}g}"


def verdict_h1(results: Mapping[str, Mapping], alpha: float, dd=DD_CONDITIONS, baseline="Na") -> dict:
    """H1: each DD condition has a significantly lower tracking error than Na."""
    locations = {}
    for location, measure in FAMILIES["tracking_error"].items():
        if measure not in results:
            continue
        checks, parts = [], []
        for c in dd:
            rel = relation(results[measure], c, baseline, alpha)
            ok = rel["significant"] and rel["direction"] == "<"
            checks.append("supported" if ok else "not testable" if rel["p_holm"] is None else "not supported")
            state = ("significantly lower" if ok else "significantly higher" if rel["significant"]
                     else "not significantly different")
            parts.append(f"{c} median {_fmt(rel['median_a'])} vs {baseline} {_fmt(rel['median_b'])}: "
                         f"{state} (Holm p = {_fmt(rel['p_holm'])})")
        locations[location] = {"measure": measure, "verdict": _combine(checks), "per_condition": dict(zip(dd, checks)),
                               "reason": "; ".join(parts)}
    return {"claim": f"{', '.join(dd)} lower tracking error than {baseline}",
            "verdict": _combine([v["verdict"] for v in locations.values()]), "locations": locations}


def verdict_ordering(result: Mapping, order: Sequence[str], alpha: float) -> dict:
    """One H2 ordering (smallest first) in one measure.

    supported: medians strictly in the order and both adjacent differences significant in the
    predicted direction; not supported: a difference significant against the prediction, or none
    of the three predicted differences significant; partly: otherwise. Not testable without data.
    """
    medians = [result["descriptives"].get(c, {}).get("median") for c in order]
    rels = [relation(result, a, b, alpha) for a, b in (
        (order[0], order[1]), (order[1], order[2]), (order[0], order[2]))]
    claim = " < ".join(order)
    if any(m is None for m in medians) or any(r["p_holm"] is None for r in rels):
        return {"claim": claim, "verdict": "not testable", "medians": medians, "reason": "missing data"}
    ordered = medians[0] < medians[1] < medians[2]
    confirmed = [r["significant"] and r["direction"] == "<" for r in rels]
    contradicted = [r["significant"] and r["direction"] == ">" for r in rels]
    if ordered and confirmed[0] and confirmed[1]:
        verdict = "supported"
    elif any(contradicted) or not any(confirmed):
        verdict = "not supported"
    else:
        verdict = "partly"
    med_text = ", ".join(f"{c} {_fmt(m)}" for c, m in zip(order, medians))
    rel_text = "; ".join(
        f"{r['a']} vs {r['b']}: " + ("significantly lower" if ok else "significantly higher" if bad
                                     else "not significant") + f" (Holm p = {_fmt(r['p_holm'])})"
        for r, ok, bad in zip(rels, confirmed, contradicted))
    reason = f"medians {med_text} ({'in' if ordered else 'not in'} the predicted order); {rel_text}"
    return {"claim": claim, "verdict": verdict, "medians": medians, "medians_ordered": ordered,
            "relations": rels, "reason": reason}


def verdict_h2(results: Mapping[str, Mapping], alpha: float, orderings=ORDERINGS) -> dict:
    families = {}
    for family, order in orderings.items():
        per_location = {location: {"measure": m, **verdict_ordering(results[m], order, alpha)}
                        for location, m in FAMILIES.get(family, {}).items() if m in results}
        if per_location:
            families[family] = {"claim": " < ".join(order), "locations": per_location,
                                "verdict": _combine([v["verdict"] for v in per_location.values()])}
    return {"verdict": _combine([f["verdict"] for f in families.values()]), "families": families}


def verdict_h3(results: Mapping[str, Mapping], dtw_result: Mapping | None, alpha: float,
               reference="Ha", dd=DD_CONDITIONS) -> dict:
    """H3: which DD variant is most similar to Ha, by TOST (most equivalent measures) and by DTW."""
    counts = {c: 0 for c in dd}
    tested = 0
    for result in results.values():
        for t in result["tost"]:
            other = t["b"] if t["a"] == reference else t["a"] if t["b"] == reference else None
            if other in counts and t["p_holm"] is not None:
                tested += 1
                counts[other] += int(t["equivalent"])
    best = max(counts.values()) if counts else 0
    tost_winners = [c for c, n in counts.items() if n == best and best > 0]
    by_tost = {"equivalent_measures": counts, "tests": tested, "most_similar": tost_winners}
    by_dtw = {"most_similar": None, "significant": False}
    if dtw_result and dtw_result["n_complete"] > 0:
        means = {c: dtw_result["descriptives"][c]["mean"] for c in dtw_result["variants"]}
        winner = min(means, key=means.get)
        anova_p = dtw_result["anova"]["p"]
        beats_all = all(e["significant"] for e in dtw_result["posthoc"] if winner in (e["a"], e["b"]))
        by_dtw = {"mean_distance": means, "most_similar": winner, "anova_p": anova_p,
                  "significant": bool(anova_p is not None and anova_p < alpha and beats_all)}
    tost_unique = len(tost_winners) == 1
    dtw_sig = by_dtw["significant"]
    if tost_unique and dtw_sig and tost_winners[0] == by_dtw["most_similar"]:
        verdict, reason = "supported", f"{tost_winners[0]} singled out by both TOST and DTW"
    elif tost_unique and dtw_sig:
        verdict, reason = "partly", (f"criteria disagree: TOST singles out {tost_winners[0]}, "
                                     f"DTW {by_dtw['most_similar']}")
    elif tost_unique or dtw_sig:
        which = f"TOST singles out {tost_winners[0]}" if tost_unique else f"DTW singles out {by_dtw['most_similar']}"
        verdict, reason = "partly", f"{which}; the other criterion singles out no variant"
    else:
        verdict, reason = "not supported", "neither TOST nor DTW singles out one variant"
    reason += (f" (TOST equivalences per variant: {counts}; DTW mean distances: "
               f"{ {c: _fmt(m) for c, m in by_dtw.get('mean_distance', {}).items()} }, "
               f"significant: {dtw_sig})")
    return {"claim": f"one of {', '.join(dd)} is most similar to {reference}", "verdict": verdict,
            "by_tost": by_tost, "by_dtw": by_dtw, "reason": reason}


# ---------------------------------------------------------------- everything

METHODS = {
    "normality": "Lilliefors test (statsmodels lilliefors, KS statistic against N(mean, sd) with "
                 "estimated parameters, table p clipped to [0.001, 0.2]) per condition on standardised values",
    "omnibus": "Friedman chi-square (scipy friedmanchisquare) on subjects complete in every condition",
    "posthoc": "Wilcoxon signed-rank (scipy wilcoxon, zero_method='wilcox', method='auto'), every pair, "
               "Holm-corrected per measure (statsmodels multipletests 'holm'); "
               "r = Z/sqrt(N), Z the signed normal approximation (no continuity correction), Z > 0 when "
               "the first condition is larger",
    "tost": "robust paired TOST as R equivalence::rtost (Yuen's dependent-samples test, trimmed means, "
            "winsorized variances; written by hand on scipy), Holm-corrected per measure across the selected pairs",
    "dtw": "DTW distance (dtaidistance) of each DD variant's 10 Hz PD12 series to Ha's per subject; "
           "one-way repeated-measures ANOVA (statsmodels AnovaRM); paired t-tests (scipy ttest_rel), Holm",
    "significance": "a post-hoc difference counts only if the Friedman test is significant and its Holm p < alpha",
}


def run_all(rows: Sequence[Mapping], pd12_series: Mapping | None = None, alpha: float = 0.05, *,
            measures: Sequence[str] = MEASURES, conditions: Sequence[str] = CONDITIONS,
            tost_pairs: Sequence[tuple[str, str]] = TOST_PAIRS, tost_margin=None,
            tost_margin_sd: float = 0.5, r_n: str = "observations", dtw: DtwFn | None = None,
            orderings: Mapping[str, Sequence[str]] = ORDERINGS, tost_trim: float = 0.2) -> dict:
    """Every test of the study and the verdicts on H1-H3, as plain JSON (``stats.json``).

    ``tost_margin``: ``None`` (default) -> ε = ``tost_margin_sd`` x pooled SD of the pair; a float,
    or a mapping measure -> ε in the measure's units. ``r_n``: 'observations' (N = 2 x pairs) or
    'pairs'. ``dtw``: a function ``(a, b) -> distance`` (default dtaidistance ``distance_fast``).
    ``tost_trim``: the share trimmed from each end for the TOST (rtost's ``tr``, 0.2; 0 gives the
    classical paired TOST on means).
    """
    if not 0.0 <= tost_trim < 0.5:
        raise ValueError(f"tost_trim must be in [0, 0.5), got {tost_trim!r}")
    if r_n not in ("observations", "pairs"):
        raise ValueError(f"r_n must be 'observations' or 'pairs', got {r_n!r}")
    rows = list(rows)
    results = {m: analyse_measure(rows, m, conditions, alpha, tost_pairs, tost_margin, tost_margin_sd, r_n, tost_trim)
               for m in measures}
    dtw_result = dtw_analysis(pd12_series, alpha, dtw=dtw) if pd12_series else None
    out = {
        "alpha": alpha,
        "conditions": list(conditions),
        "n_trials": len(rows),
        "methods": {**METHODS, "tost_margin": "given" if tost_margin is not None
                    else f"epsilon = {tost_margin_sd} x sqrt((sd_a^2 + sd_b^2)/2) of the pair",
                    "r_N": "N = 2 x pairs (all observations)" if r_n == "observations" else "N = pairs",
                    "tost_trim": tost_trim},
        "measures": results,
        "dtw": dtw_result,
        "hypotheses": {
            "H1": verdict_h1(results, alpha),
            "H2": verdict_h2(results, alpha, orderings),
            "H3": verdict_h3(results, dtw_result, alpha),
        },
    }
    return to_json(out)


def to_json(obj):
    """Plain JSON types: numpy scalars to Python, NaN/inf to None, tuples to lists."""
    if isinstance(obj, Mapping):
        return {str(k): to_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [to_json(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _finite_or_none(obj)
    return obj
