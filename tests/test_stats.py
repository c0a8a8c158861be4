"""Statistics of the study on synthetic tables whose answer is known by construction."""

import json
import math

import numpy as np
import pytest
from scipy import stats as sps
from statsmodels.stats.diagnostic import lilliefors
from statsmodels.stats.multitest import multipletests

from ddteleop import stats

CONDS = stats.CONDITIONS


def make_rows(shift, n=12, noise=0.2, seed=0, measures=stats.MEASURES):
    """One trial per subject and condition: subject level + shift[measure][condition] + noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n):
        level = rng.normal(5.0, 0.5)
        for c in CONDS:
            row = {"subject": s, "condition": c}
            for m in measures:
                row[m] = level + shift.get(m, {}).get(c, 0.0) + rng.normal(0.0, noise)
            rows.append(row)
    return rows


def paper_like_shift(tracking=None, interaction=None):
    """H1 and H2 true: tracking Tk < nP < In << Na; forces, PD and effort In < nP < Tk."""
    tracking = tracking or {"Tk": 0.0, "nP": 1.0, "In": 2.0, "Ha": 1.0, "Na": 4.0}
    interaction = interaction or {"In": 0.0, "nP": 1.0, "Tk": 2.0, "Ha": 1.0, "Na": 0.5}
    return {m: dict(tracking if m.startswith("rms") else interaction) for m in stats.MEASURES}


def pair(result, a, b):
    return next(p for p in result["posthoc"] if (p["a"], p["b"]) in ((a, b), (b, a)))


def test_large_shift_is_significant_after_holm_identical_is_not():
    rows = make_rows({"rms_on_path_m": {"Na": 3.0}}, measures=["rms_on_path_m"])
    for row in rows:  # Tk an exact copy of nP
        if row["condition"] == "Tk":
            row["rms_on_path_m"] = next(r["rms_on_path_m"] for r in rows
                                        if r["subject"] == row["subject"] and r["condition"] == "nP")
    res = stats.analyse_measure(rows, "rms_on_path_m")
    assert res["friedman"]["p"] < 0.001
    for c in ("nP", "Tk", "In", "Ha"):
        p = pair(res, c, "Na")
        assert p["significant"] and p["p_holm"] < 0.05
    same = pair(res, "nP", "Tk")
    assert same["p"] == 1.0 and same["r"] == 0.0 and not same["significant"]
    # Pure noise between nP, In and Ha: nothing there survives Holm.
    assert not any(pair(res, a, b)["significant"] for a, b in (("nP", "In"), ("nP", "Ha"), ("In", "Ha")))


def test_holm_matches_multipletests_and_friedman_matches_scipy():
    rows = make_rows({"map_effort_W": {"Tk": 0.3, "In": -0.2, "Na": 0.1}}, noise=0.3, seed=3,
                     measures=["map_effort_W"])
    res = stats.analyse_measure(rows, "map_effort_W")
    raw = [p["p"] for p in res["posthoc"]]
    expected = multipletests(raw, alpha=0.05, method="holm")[1]
    assert [p["p_holm"] for p in res["posthoc"]] == pytest.approx(list(expected))
    assert len(res["posthoc"]) == 10
    _, matrix, _ = stats.complete_matrix(stats.subject_table(rows, "map_effort_W"), CONDS)
    assert res["friedman"]["statistic"] == pytest.approx(sps.friedmanchisquare(*matrix.T).statistic)
    assert stats.holm([0.01, None, 0.04]) == pytest.approx([0.02, None, 0.04])
    import gc

    assert gc.get_freeze_count() == 0  # holm's freeze around multipletests is undone


def test_effect_size_r_sign_and_size():
    rng = np.random.default_rng(1)
    y = rng.normal(0, 1, 12)
    x = y + 2.0 + rng.normal(0, 0.1, 12)
    up = stats.wilcoxon_pair(x, y)
    down = stats.wilcoxon_pair(y, x)
    assert up["r"] > 0.5 and down["r"] == pytest.approx(-up["r"])
    assert up["N"] == 24 and up["r"] == pytest.approx(up["z"] / math.sqrt(24))
    # Every difference positive: the largest |Z| possible for 12 pairs.
    assert up["z"] == pytest.approx(78 / 2 / math.sqrt(12 * 13 * 25 / 24))
    per_pair = stats.wilcoxon_pair(x, y, r_n="pairs")
    assert per_pair["r"] == pytest.approx(up["r"] * math.sqrt(2))
    weak = stats.wilcoxon_pair(y + rng.normal(0, 1, 12) * 0.5, y)
    assert abs(weak["r"]) < up["r"]


def test_tost_finds_equivalence_for_near_identical_pairs_not_for_shifted():
    rows = make_rows({m: {"nP": 0.01, "Tk": 1.5, "In": -1.5} for m in ["pd_diff_on"]},
                     noise=0.2, measures=["pd_diff_on"])
    res = stats.analyse_measure(rows, "pd_diff_on")
    tost = {t["b"]: t for t in res["tost"]}
    assert set(tost) == {"nP", "Tk", "In"} and all(t["a"] == "Ha" for t in tost.values())
    assert tost["nP"]["equivalent"] and tost["nP"]["p_holm"] < 0.05
    assert not tost["Tk"]["equivalent"] and not tost["In"]["equivalent"]
    # Default margin: half the pooled SD of the pair; the Holm correction is over the three pairs.
    assert tost["nP"]["margin_rule"] == "0.5 x pooled SD"
    expected = multipletests([tost[c]["p"] for c in ("nP", "Tk", "In")], method="holm")[1]
    assert [tost[c]["p_holm"] for c in ("nP", "Tk", "In")] == pytest.approx(list(expected))
    # A given margin wider than the shift makes Tk equivalent too.
    wide = stats.analyse_measure(rows, "pd_diff_on", tost_margin={"pd_diff_on": 5.0})
    assert all(t["equivalent"] and t["epsilon"] == 5.0 for t in wide["tost"])


def _winsorized(a, g):
    """By hand, as R's winvar does it: the g smallest become the (g+1)-th smallest, likewise at the top."""
    a = np.asarray(a, dtype=float)
    order = np.sort(a)
    return np.clip(a, order[g], order[len(a) - 1 - g])


def test_yuen_paired_matches_its_definition_worked_by_hand():
    rng = np.random.default_rng(3)
    x = rng.normal(1.0, 1.0, 12)
    y = x + rng.normal(0.3, 0.5, 12)
    x[0] = 40.0  # an outlier, trimmed away
    res = stats.yuen_paired(x, y, trim=0.2)
    n, g = 12, 2  # floor(0.2 x 12)
    h = n - 2 * g
    wx, wy = _winsorized(x, g), _winsorized(y, g)
    q1 = ((wx - wx.mean()) ** 2).sum()
    q2 = ((wy - wy.mean()) ** 2).sum()
    q3 = ((wx - wx.mean()) * (wy - wy.mean())).sum()
    tm = lambda a: np.sort(a)[g:n - g].mean()  # noqa: E731
    assert res["h"] == h and res["df"] == h - 1
    assert res["diff"] == pytest.approx(tm(x) - tm(y))
    assert res["se"] == pytest.approx(math.sqrt((q1 + q2 - 2 * q3) / (h * (h - 1))))


def test_robust_tost_without_trimming_is_the_classical_paired_tost():
    from statsmodels.stats.weightstats import ttost_paired

    rng = np.random.default_rng(5)
    for shift, eps in ((0.05, 0.4), (0.3, 0.4), (-0.2, 0.25), (1.0, 0.3)):
        x = rng.normal(0.0, 1.0, 12)
        y = x - shift + rng.normal(0.0, 0.3, 12)
        p, _, _ = ttost_paired(x, y, -eps, eps)
        assert stats.tost_pair(x, y, eps, trim=0.0)["p"] == pytest.approx(p, rel=1e-9)


def test_robust_tost_resists_an_outlier_that_breaks_the_classical_one():
    rng = np.random.default_rng(7)
    x = rng.normal(0.0, 1.0, 12)
    y = x + rng.normal(0.0, 0.1, 12)
    y[3] += 6.0  # one subject's wild trial
    eps = 0.4
    robust, classical = stats.tost_pair(x, y, eps), stats.tost_pair(x, y, eps, trim=0.0)
    assert robust["p"] < 0.05 and robust["trim"] == 0.2
    assert classical["p"] > 0.05
    lo, hi = robust["ci"]
    assert -eps < lo <= robust["mean_diff"] <= hi < eps  # rtost's own criterion: the 90 % CI inside the margin
    # too few pairs left after trimming: no p, and a reason
    short = stats.tost_pair(x[:3], y[:3], eps, trim=0.4)  # 1 pair left
    assert short["p"] is None and "after trimming" in short["note"]


def test_incomplete_subjects_are_dropped_and_counted():
    rows = make_rows(paper_like_shift())
    rows = [r for r in rows if not (r["subject"] == 4 and r["condition"] == "Ha")]
    rows[0]["rms_on_path_m"] = float("nan")  # subject 0, nP: not measured
    res = stats.analyse_measure(rows, "rms_on_path_m")
    assert res["n_subjects"] == 12 and res["n_complete"] == 10
    assert res["dropped_subjects"] == ["0", "4"]
    assert res["friedman"]["n"] == 10 and all(p["n_pairs"] == 10 for p in res["posthoc"])
    other = stats.analyse_measure(rows, "rms_off_path_m")
    assert other["dropped_subjects"] == ["4"]


def test_nan_and_csv_strings_are_handled_without_crashing():
    rows = make_rows(paper_like_shift())
    for r in rows:
        r["pd_diff_off"] = "" if r["condition"] == "Na" else r["pd_diff_off"]  # never off path in Na
        r["rms_on_path_m"] = str(r["rms_on_path_m"])                            # CSV text
    r = rows[3]
    r["internal_force_off_N"] = "nan"
    out = stats.run_all(rows, None, measures=["pd_diff_off", "rms_on_path_m", "internal_force_off_N"])
    json.dumps(out, allow_nan=False)
    off = out["measures"]["pd_diff_off"]
    assert off["n_complete"] == 0 and len(off["dropped_subjects"]) == 12
    assert off["friedman"]["p"] is None and all(p["p"] is None for p in off["posthoc"])
    assert out["hypotheses"]["H2"]["families"]["pd_diff"]["locations"]["off"]["verdict"] == "not testable"
    assert out["measures"]["rms_on_path_m"]["friedman"]["p"] < 0.001
    assert out["measures"]["internal_force_off_N"]["n_complete"] == 11
    assert out["dtw"] is None


def test_normality_is_lilliefors_on_standardised_values():
    rng = np.random.default_rng(2)
    normal = rng.normal(3.0, 2.0, 200)
    skewed = rng.exponential(1.0, 200)
    a, b = stats.normality(normal), stats.normality(skewed)
    assert a["test"] == "lilliefors" and a["normal"] is True
    assert b["normal"] is False and b["p"] < 0.01
    assert a["statistic"] == pytest.approx(lilliefors(normal, pvalmethod="table")[0])
    assert stats.normality([1.0, 2.0, 3.0])["p"] is None
    assert stats.normality([2.0] * 12)["note"] == "constant values"


def test_omnibus_gate_keeps_posthoc_unread_when_friedman_is_not_significant():
    result = {"descriptives": {"Tk": {"median": 1.0}, "Na": {"median": 2.0}},
              "friedman": {"p": 0.3},
              "posthoc": [{"a": "Tk", "b": "Na", "z": -2.5, "p_holm": 0.01, "significant": True}]}
    assert not stats.relation(result, "Tk", "Na", 0.05)["significant"]
    result["friedman"]["p"] = 0.01
    rel = stats.relation(result, "Na", "Tk", 0.05)
    assert rel["significant"] and rel["direction"] == ">" and rel["z"] == 2.5


H12 = ["rms_on_path_m", "rms_off_path_m", "internal_force_on_N"]


def test_h1_and_h2_verdicts_flip_with_the_data():
    good = stats.run_all(make_rows(paper_like_shift(), measures=H12), measures=H12)
    h = good["hypotheses"]
    assert h["H1"]["verdict"] == "supported"
    assert h["H2"]["verdict"] == "supported"
    assert all(f["verdict"] == "supported" for f in h["H2"]["families"].values())

    flipped = paper_like_shift(tracking={"Tk": 2.0, "nP": 1.0, "In": 0.0, "Ha": 1.0, "Na": -2.0},
                               interaction={"In": 2.0, "nP": 1.0, "Tk": 0.0, "Ha": 1.0, "Na": 0.5})
    h = stats.run_all(make_rows(flipped, measures=H12), measures=H12)["hypotheses"]
    assert h["H1"]["verdict"] == "not supported"
    assert "significantly higher" in h["H1"]["locations"]["on"]["reason"]
    assert h["H2"]["verdict"] == "not supported"

    # Only Tk < nP significant, nP ~ In: the tracking ordering is partly supported.
    partial = paper_like_shift(tracking={"Tk": 0.0, "nP": 1.5, "In": 1.5, "Ha": 1.0, "Na": 4.0})
    te = stats.run_all(make_rows(partial, measures=H12), measures=H12)["hypotheses"]["H2"]["families"]["tracking_error"]
    assert te["locations"]["on"]["verdict"] == "partly"
    assert "Tk vs nP: significantly lower" in te["locations"]["on"]["reason"]

    # No differences at all: nothing supported, and the reason says so.
    none = stats.run_all(make_rows({}, seed=5, measures=H12), measures=H12)["hypotheses"]
    assert none["H1"]["verdict"] == "not supported" and none["H2"]["verdict"] == "not supported"


def constructed_series(close_to, n_subjects=12, seed=0):
    """PD12 series where ``close_to`` is a tiny perturbation of Ha and the others are far."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 6, 60)
    out = {}
    for s in range(n_subjects):
        ha = 0.5 + 0.3 * np.sin(t + rng.uniform(0, 1))
        out[s] = {"Ha": ha}
        for c, offset in zip(stats.DD_CONDITIONS, (0.2, 0.3, 0.4)):
            off = 0.01 if c == close_to else offset
            out[s][c] = ha + off + rng.normal(0, 0.02, t.size)
    return out


def test_dtw_anova_on_constructed_distances():
    # DTW replaced by a known distance: each subject's distances are given exactly.
    dist = {"nP": 1.0, "Tk": 3.0, "In": 2.0}
    rng = np.random.default_rng(4)
    offsets = {s: rng.normal(0, 0.3) for s in range(8)}
    noise = {(s, c): rng.normal(0, 0.1) for s in range(8) for c in dist}
    series = {s: {"Ha": [0.0], **{c: [float(s), dist[c]] for c in dist}} for s in range(8)}

    def fake_dtw(a, b):
        s, c = int(b[0]), next(k for k, v in dist.items() if v == b[1])
        return dist[c] + offsets[s] + noise[(s, c)]

    res = stats.dtw_analysis(series, dtw=fake_dtw)
    d = np.array([[res["distances"][str(s)][c] for c in stats.DD_CONDITIONS] for s in range(8)])
    # One-way repeated-measures ANOVA by its textbook sums of squares.
    n, k = d.shape
    grand = d.mean()
    ss_cond = n * ((d.mean(axis=0) - grand) ** 2).sum()
    ss_subj = k * ((d.mean(axis=1) - grand) ** 2).sum()
    ss_err = ((d - grand) ** 2).sum() - ss_cond - ss_subj
    f = (ss_cond / (k - 1)) / (ss_err / ((k - 1) * (n - 1)))
    assert res["anova"]["F"] == pytest.approx(f)
    assert res["anova"]["df_num"] == 2 and res["anova"]["df_den"] == 14 and res["anova"]["p"] < 1e-6
    t = {(e["a"], e["b"]): e for e in res["posthoc"]}
    assert t[("nP", "Tk")]["p"] == pytest.approx(sps.ttest_rel(d[:, 0], d[:, 1]).pvalue)
    assert all(e["significant"] for e in res["posthoc"])


def test_pd12_series_from_rows_feeds_the_dtw_analysis():
    series = constructed_series("In", n_subjects=3)
    rows = [{"subject": s, "condition": c, "pd12_series_10hz": list(v)} for s, by_c in series.items()
            for c, v in by_c.items()]
    rows.append({"subject": 9, "condition": "Ha", "pd12_series_10hz": None})
    got = stats.pd12_series_from_rows(rows)
    assert set(got) == {"0", "1", "2"} and got["1"]["Tk"] == list(series[1]["Tk"])
    assert stats.dtw_analysis(got)["distances"] == stats.dtw_analysis(series)["distances"]
    from ddteleop.evaluation import dtw_distance  # the measure module's DTW, as the runner may pass it

    passed = stats.dtw_analysis(got, dtw=dtw_distance)["distances"]
    assert passed["2"]["Tk"] == pytest.approx(stats.dtw_analysis(got)["distances"]["2"]["Tk"])


def test_dtw_default_distance_drops_incomplete_subjects_and_nan_samples():
    series = constructed_series("Tk", n_subjects=6)
    series[0]["In"][3] = np.nan
    series[5]["nP"] = []
    del series[4]["Ha"]
    res = stats.dtw_analysis(series)
    assert res["n_complete"] == 4 and res["dropped_subjects"] == ["4", "5"]
    assert res["nonfinite_samples_removed"] == 1
    assert min(res["descriptives"], key=lambda c: res["descriptives"][c]["mean"]) == "Tk"
    identical = stats.dtw_analysis({1: {"Ha": [0.1, 0.5], "nP": [0.1, 0.5], "Tk": [0.1, 0.1, 0.5], "In": [1.0]}})
    assert identical["distances"]["1"]["nP"] == 0.0 and identical["distances"]["1"]["Tk"] == 0.0
    assert identical["distances"]["1"]["In"] == pytest.approx(math.sqrt(0.9**2 + 0.5**2))
    assert identical["anova"]["p"] is None  # one subject: no ANOVA


def h3_for(shift, close_to, measures=("rms_on_path_m", "internal_force_on_N", "pd_diff_on")):
    rows = make_rows({m: shift for m in measures}, noise=0.05, measures=measures)
    results = {m: stats.analyse_measure(rows, m) for m in measures}
    series = constructed_series(close_to) if close_to else None
    return stats.verdict_h3(results, stats.dtw_analysis(series) if series else None, 0.05)


def test_h3_names_the_variant_closest_to_ha_and_flips_with_it():
    near_np = {"nP": 1.0, "Ha": 1.0, "Tk": 2.5, "In": -0.5, "Na": 3.0}
    h3 = h3_for(near_np, "nP")
    assert h3["verdict"] == "supported"
    assert h3["by_tost"]["most_similar"] == ["nP"] and h3["by_dtw"]["most_similar"] == "nP"
    counts = h3["by_tost"]["equivalent_measures"]
    assert counts["nP"] == 3 and counts["Tk"] == counts["In"] == 0 and h3["by_tost"]["tests"] == 9

    near_in = {"In": 1.0, "Ha": 1.0, "Tk": 2.5, "nP": -0.5, "Na": 3.0}
    h3 = h3_for(near_in, "In")
    assert h3["verdict"] == "supported" and h3["by_dtw"]["most_similar"] == "In"
    assert h3["by_tost"]["most_similar"] == ["In"]

    # The criteria disagree: TOST says In, DTW says Tk.
    h3 = h3_for(near_in, "Tk")
    assert h3["verdict"] == "partly" and "disagree" in h3["reason"]

    far = {"In": 2.0, "Ha": 0.0, "Tk": 3.0, "nP": -2.0, "Na": 3.0}
    h3 = h3_for(far, None)
    assert h3["verdict"] == "not supported" and h3["by_tost"]["most_similar"] == []


def test_run_all_is_plain_json_and_names_its_methods():
    out = stats.run_all(make_rows(paper_like_shift()), constructed_series("nP", 4))
    text = json.dumps(out, allow_nan=False)
    assert json.loads(text) == out
    assert set(out["measures"]) == set(stats.MEASURES)
    assert "lilliefors" in out["methods"]["normality"].lower()
    assert out["methods"]["r_N"].startswith("N = 2 x pairs")
    with pytest.raises(ValueError):
        stats.run_all([], r_n="total")
    custom = stats.run_all(make_rows(paper_like_shift()), measures=["rms_on_path_m"])
    assert list(custom["measures"]) == ["rms_on_path_m"]
