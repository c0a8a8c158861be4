"""The calibration findings judged against a study's statistics (ddteleop/calibration.py)."""

import json

import pytest

from ddteleop import calibration
from ddteleop.calibration import Finding, judge, score


def stats_with(posthoc=(), tost=(), medians=None, measure="rms_on_path_m"):
    return {"measures": {measure: {"posthoc": list(posthoc), "tost": list(tost),
                                   "descriptives": {c: {"median": m} for c, m in (medians or {}).items()}}}}


def row(a, b, z, significant, p=0.01):
    return {"a": a, "b": b, "z": z, "significant": significant, "p_holm": p if significant else 0.5}


def test_a_lower_finding_needs_the_direction_and_the_significance_whichever_way_the_pair_is_stored():
    finding = Finding("rms_on_path_m", "nP", "<", "Na")
    assert judge(finding, stats_with([row("nP", "Na", -2.0, True)]), 0.012)["reproduced"] is True
    assert judge(finding, stats_with([row("Na", "nP", 2.0, True)]), 0.012)["reproduced"] is True
    wrong_way = judge(finding, stats_with([row("nP", "Na", 2.0, True)]), 0.012)
    assert wrong_way["reproduced"] is False and wrong_way["emulation"].startswith("nP > Na")
    assert judge(finding, stats_with([row("nP", "Na", -2.0, False)]), 0.012)["reproduced"] is False


def test_no_difference_equivalence_and_size_findings():
    same = Finding("rms_on_path_m", "In", "=", "Na")
    assert judge(same, stats_with([row("Na", "In", 1.0, False)]), 0.012)["reproduced"] is True
    assert judge(same, stats_with([row("Na", "In", 1.0, True)]), 0.012)["reproduced"] is False
    equivalent = Finding("rms_on_path_m", "In", "~", "Ha")
    tost = {"a": "Ha", "b": "In", "p_holm": 0.01, "equivalent": True, "margin_rule": "0.5 x pooled SD"}
    assert judge(equivalent, stats_with(tost=[tost]), 0.012)["reproduced"] is True
    assert judge(equivalent, stats_with(tost=[{**tost, "equivalent": False}]), 0.012)["reproduced"] is False
    around = Finding("rms_off_path_m", "Na", "> size")
    assert judge(around, stats_with(medians={"Na": 0.015}, measure="rms_off_path_m"), 0.012)["reproduced"] is True
    assert judge(around, stats_with(medians={"Na": 0.010}, measure="rms_off_path_m"), 0.012)["reproduced"] is False


def test_what_the_statistics_lack_is_not_judged_and_not_counted():
    result = score({"measures": {}}, 0.012)
    assert result["judged"] == 0 and result["reproduced"] == 0 and result["total"] == len(calibration.FINDINGS)
    lines = calibration.markdown_lines(result)
    assert lines[0].startswith("## The paper's calibration findings") and len(lines) == 6 + result["total"] + 1


def test_every_finding_of_calibration_md_is_there_once():
    texts = [(f.measure, f.text) for f in calibration.FINDINGS]
    assert len(texts) == len(set(texts)) == 34
    # calibration.md's counts: on the path 8 pairs and one equivalence; off it 9 pairs and 5 sizes;
    # effort 10 pairs and one equivalence
    by_measure = {m: sum(1 for f in calibration.FINDINGS if f.measure == m) for m in calibration.FAMILIES}
    assert by_measure == {"rms_on_path_m": 9, "rms_off_path_m": 14, "map_effort_W": 11}


# ---------------------------------------------------------------------- bench/calibrate.py

def _calibrate_module():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "calibrate.py"
    spec = importlib.util.spec_from_file_location("bench_calibrate", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_calibration_grid_is_parsed_and_bad_names_refused():
    cal = _calibrate_module()
    grid = cal.parse_grid(["margin_sd=1:3,2:5", "drift_coefficient_s=0.05:0.15"])
    assert grid == {"margin_sd": [(1.0, 3.0), (2.0, 5.0)], "drift_coefficient_s": [(0.05, 0.15)]}
    with pytest.raises(SystemExit):
        cal.parse_grid(["no_such_parameter=1:2"])


def test_the_effort_magnitude_term_is_the_distance_from_table_4():
    cal = _calibrate_module()
    rows = [{"a": a, "b": b, "r": -r if (a, b) == ("nP", "Tk") else r} for (a, b), r in cal.EFFORT_R.items()]
    assert cal.effort_r_distance({"measures": {"map_effort_W": {"posthoc": rows}}}) == pytest.approx(0.0)
    # a pair given the other way round is matched, and every r off by 0.1 gives 0.1
    rows = [{"a": b, "b": a, "r": r + 0.1} for (a, b), r in cal.EFFORT_R.items()]
    assert cal.effort_r_distance({"measures": {"map_effort_W": {"posthoc": rows}}}) == pytest.approx(0.1)
    assert cal.effort_r_distance({}) == 1.0  # nothing to compare: the worst distance


def test_a_grid_on_dask_workers_gives_what_it_gives_in_one_process(tmp_path):
    """``--jobs 2`` runs the points' studies as Dask tasks; every point, score and statistic is
    the same as the studies run one after another here (short trials of three subjects)."""
    cal = _calibrate_module()
    common = ["--subjects", "3", "--laps", "0.05", "--grid", "resistance_aversion=0.3:0.8,0:0"]
    assert cal.main(["--out", str(tmp_path / "here"), *common]) == 0
    assert cal.main(["--out", str(tmp_path / "dask"), "--jobs", "2", *common]) == 0
    here, dask = (json.loads((tmp_path / d / "calibration.json").read_text()) for d in ("here", "dask"))
    assert [p["ranges"] for p in here["points"]] == [p["ranges"] for p in dask["points"]]
    assert here == dask
    for i in range(2):
        name = f"stats-{i}-seed0.json"
        assert (tmp_path / "here" / name).read_text() == (tmp_path / "dask" / name).read_text()


# ---------------------------------------------------------------------- bench/effort_decomposition.py

def test_the_effort_decomposition_adds_up_to_eq_17():
    """The shares ``bench/effort_decomposition.py`` splits MAP_T into add up: on + off, out + back,
    the phases, and mean|P1| + mean|P2| is ``evaluation.map_effort`` (eq. 17) of the same arrays."""
    import importlib.util
    from pathlib import Path

    import numpy as np

    from ddteleop.evaluation import map_effort
    from services.common.task import Task

    path = Path(__file__).resolve().parents[1] / "bench" / "effort_decomposition.py"
    spec = importlib.util.spec_from_file_location("bench_effort_decomposition", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)

    task = Task.load()
    rng = np.random.default_rng(3)
    n = 2000
    arc = np.linspace(0.0, 0.3, n)
    e = 0.02 * np.sin(np.linspace(0.0, 6.0, n))
    pts = np.array([task.point_at(s)[0] + task.point_at(s)[2] * d for s, d in zip(arc, e)])
    t_s = np.arange(n) * 1e-3
    arrays = {"velocity_m_s": rng.normal(0.0, 0.02, (n, 2)), "hand_force_N": rng.normal(0.0, 5.0, (n, 2)),
              "assistance_force_N": rng.normal(0.0, 5.0, (n, 2)), "on_path": np.abs(e) < 0.01,
              "position_m": pts, "arc_length_m": arc, "perpendicular_error_m": e, "t_s": t_s,
              "stiffness_N_m": np.full(n, 500.0)}
    phases = [(t, "follow" if t < 0.5 else ("detour" if t < 1.5 else "wait")) for t in t_s]
    r = module.split(arrays, task, phases)
    assert r["P1"] + r["P2"] == pytest.approx(map_effort(arrays["velocity_m_s"], arrays["hand_force_N"],
                                                         arrays["assistance_force_N"]))
    assert r["P1_on"] + r["P1_off"] == pytest.approx(r["P1"])
    assert r["P2_on"] + r["P2_off"] == pytest.approx(r["P2"])
    assert r["P1_out"] + r["P1_back"] == pytest.approx(r["P1_off"])
    assert r["ph_follow"] + r["ph_detour"] + r["ph_wait"] == pytest.approx(1.0)
    assert r["ph_follow"] == pytest.approx(0.25, abs=0.05) and r["ph_wait"] == pytest.approx(0.25, abs=0.05)
    assert 0.0 < r["P1_net"] < r["P1"]  # random power mostly cancels within 0.5 s
