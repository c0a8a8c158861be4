"""Sec. 5.2 measures: RMS (eq. 14), internal force, physical dominance (eqs. 15-16), MAP_T (eq. 17), DTW."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from services.common.config import ConfigError
from ddteleop.evaluation import (
    EvaluationConfig,
    downsample,
    dtw_distance,
    evaluate_trial,
    map_effort,
    mean_internal_force,
    pd_diff,
    physical_dominance,
    rms_error,
)

forces = st.floats(-1e3, 1e3, allow_nan=False, allow_subnormal=False)


def test_rms_by_hand():
    e = np.array([0.003, -0.004, 0.0, 0.012])
    assert rms_error(e) == pytest.approx(math.sqrt((9 + 16 + 0 + 144) / 4) * 1e-3)
    mask = np.array([True, True, False, False])
    assert rms_error(e, mask) == pytest.approx(math.sqrt((9 + 16) / 2) * 1e-3)  # = 3.5355 mm
    assert math.isnan(rms_error(e, np.zeros(4, bool)))
    with pytest.raises(ValueError):
        rms_error(e, np.ones(3, bool))


def test_mean_internal_force_by_hand():
    f1 = [2.0, 6.0, 2.0, 0.0]
    f2 = [-5.0, -4.0, 5.0, 3.0]  # |f_i| = 2, 4, 0, 0
    assert mean_internal_force(f1, f2) == pytest.approx(1.5)
    assert mean_internal_force(f1, f2, [True, True, False, False]) == pytest.approx(3.0)
    assert math.isnan(mean_internal_force(f1, f2, [False] * 4))


def test_physical_dominance_by_hand():
    f1 = np.array([3.0, 6.0, 2.0, 4.0, 0.0, 5.0, 0.0])
    f2 = np.array([1.0, -4.0, -5.0, 0.0, 2.0, -5.0, 0.0])
    pd12, pd21 = physical_dominance(f1, f2)
    # same direction: f_i = 0, PD12 = 3 / 4
    assert (pd12[0], pd21[0]) == pytest.approx((0.75, 0.25))
    # opposing, |f1| > |f2|: f_i1 = 4, f_e1 = 2 = f_sum -> partner 1 fully dominant
    assert (pd12[1], pd21[1]) == pytest.approx((1.0, 0.0))
    # opposing, |f1| < |f2|: f_i1 = f1 = 2, f_e1 = 0 -> partner 2 fully dominant
    assert (pd12[2], pd21[2]) == pytest.approx((0.0, 1.0))
    # one partner pushes alone
    assert (pd12[3], pd21[3]) == (1.0, 0.0)
    assert (pd12[4], pd21[4]) == (0.0, 1.0)
    # f_sum = 0: equal opposing forces, or no force at all -> undefined (NaN)
    assert np.isnan(pd12[5:]).all() and np.isnan(pd21[5:]).all()
    # PD_diff = |mean PD12 - mean PD21| over defined samples: means 0.55 and 0.45
    assert pd_diff(f1, f2) == pytest.approx(abs(0.55 - 0.45))
    assert pd_diff(f1, f2, [True, True, False, False, False, False, False]) == pytest.approx(abs(0.875 - 0.125))
    assert math.isnan(pd_diff(f1, f2, [False] * 5 + [True, True]))  # only undefined samples


@given(st.lists(st.tuples(forces, forces), min_size=1, max_size=50))
def test_pd_sums_to_one_and_stays_in_unit_interval(pairs):
    f1, f2 = np.array(pairs).T
    pd12, pd21 = physical_dominance(f1, f2)
    defined = ~np.isnan(pd12)
    np.testing.assert_array_equal(defined, (f1 + f2) != 0)
    np.testing.assert_allclose(pd12[defined] + pd21[defined], 1.0, rtol=0, atol=1e-9)
    assert np.all((pd12[defined] >= -1e-12) & (pd12[defined] <= 1 + 1e-12))
    d = pd_diff(f1, f2)
    assert math.isnan(d) or 0.0 <= d <= 1.0 + 1e-9


def test_map_effort_by_hand():
    v = np.array([[0.1, 0.0], [0.0, -0.2], [0.05, 0.05]])
    f1 = np.array([[2.0, 1.0], [1.0, 3.0], [-2.0, 2.0]])  # P1 = 0.2, -0.6, 0.0
    f2 = np.array([[-1.0, 0.0], [0.0, 1.0], [4.0, 0.0]])  # P2 = -0.1, -0.2, 0.2
    assert map_effort(v, f1, f2) == pytest.approx((0.2 + 0.6 + 0.0) / 3 + (0.1 + 0.2 + 0.2) / 3)
    assert map_effort(v, f1, f2, [True, False, False]) == pytest.approx(0.3)
    with pytest.raises(ValueError, match="velocity"):
        map_effort(v[:, 0], f1, f2)


def test_downsample_by_hand():
    x = np.array([1.0, 3.0, 5.0, 7.0, np.nan, np.nan, 4.0])
    np.testing.assert_allclose(downsample(x, 2), [2.0, 6.0, np.nan, 4.0])
    np.testing.assert_allclose(downsample(x, 3), [3.0, 7.0, 4.0])
    np.testing.assert_allclose(downsample(x, 1), x)
    assert downsample([], 10).size == 0
    with pytest.raises(ValueError):
        downsample(x, 0)
    with pytest.raises(ValueError):
        downsample(x, 2.5)


def test_dtw_distance():
    a = [0.0, 1.0, 2.0, 1.0, 0.0]
    assert dtw_distance(a, a) == 0.0
    # a time-stretched copy is (nearly) free for DTW, unlike the Euclidean distance
    assert dtw_distance(a, [0.0, 0.0, 1.0, 2.0, 2.0, 1.0, 0.0]) == 0.0
    assert dtw_distance([0.0, 0.0], [1.0, 1.0]) == pytest.approx(math.sqrt(2.0))
    assert dtw_distance([0.0, np.nan, 1.0], [0.0, 1.0]) == 0.0  # undefined entries dropped
    assert math.isnan(dtw_distance([np.nan], [1.0]))
    assert dtw_distance([1.0], [2.0, 4.0]) == pytest.approx(math.sqrt(1.0 + 9.0))  # single sample


def test_dtw_distance_matches_the_reference_implementation():
    from dtaidistance import dtw

    rng = np.random.default_rng(5)
    a, b = rng.normal(size=60), rng.normal(size=75)
    assert dtw_distance(a, b) == pytest.approx(dtw.distance(a, b))  # pure-Python reference


def test_evaluation_config():
    assert EvaluationConfig().downsample_factor == 100  # 1 kHz -> 10 Hz
    with pytest.raises(ConfigError, match="series_rate_hz"):
        EvaluationConfig(series_rate_hz=2000.0)
    with pytest.raises(ConfigError, match="sample_rate_hz"):
        EvaluationConfig(sample_rate_hz=0.0)


def trial(n=1000, off=slice(400, 600)):
    rng = np.random.default_rng(1)
    on = np.ones(n, bool)
    on[off] = False
    e = np.where(on, 0.001, 0.01) * rng.choice([-1, 1], n)
    f_op = rng.normal(0, 2, n)
    f_as = -500.0 * e
    normal = np.array([0.0, 1.0])
    v = np.column_stack([np.full(n, 0.05), rng.normal(0, 0.01, n)])
    return {
        "perpendicular_error_m": e,
        "on_path": on,
        "operator_force_perp_N": f_op,
        "assistance_force_perp_N": f_as,
        "velocity_m_s": v,
        "hand_force_N": np.column_stack([np.full(n, 0.5), f_op]),
        "assistance_force_N": f_as[:, None] * normal,
    }


def test_evaluate_trial_splits_on_and_off_path():
    arrays = trial()
    out = evaluate_trial(arrays)
    assert out["samples_on"] == 800 and out["samples_off"] == 200
    assert out["rms_on_path_m"] == pytest.approx(0.001)
    assert out["rms_off_path_m"] == pytest.approx(0.01)
    on = arrays["on_path"]
    f1, f2 = arrays["operator_force_perp_N"], arrays["assistance_force_perp_N"]
    assert out["internal_force_on_N"] == pytest.approx(mean_internal_force(f1[on], f2[on]))
    assert out["internal_force_off_N"] == pytest.approx(mean_internal_force(f1[~on], f2[~on]))
    pd12, _ = physical_dominance(f1, f2)
    assert out["pd12_on"] == pytest.approx(np.nanmean(pd12[on]))
    assert out["pd_diff_off"] == pytest.approx(pd_diff(f1[~on], f2[~on]))
    assert out["pd_diff"] == pytest.approx(pd_diff(f1, f2))
    assert out["map_effort_W"] == pytest.approx(
        map_effort(arrays["velocity_m_s"], arrays["hand_force_N"], arrays["assistance_force_N"]))
    assert len(out["pd12_series_10hz"]) == 10
    assert out["pd12_series_10hz"][0] == pytest.approx(np.nanmean(pd12[:100]))
    assert set(out) == {
        "rms_on_path_m", "rms_off_path_m", "internal_force_on_N", "internal_force_off_N", "pd12_on",
        "pd12_off", "pd_diff", "pd_diff_on", "pd_diff_off", "map_effort_W", "samples_on", "samples_off",
        "pd12_series_10hz",
    }


def test_evaluate_trial_without_off_path_samples_gives_nan_not_a_crash():
    out = evaluate_trial(trial(off=slice(0, 0)))
    assert out["samples_off"] == 0
    for key in ("rms_off_path_m", "internal_force_off_N", "pd12_off", "pd_diff_off"):
        assert math.isnan(out[key])
    assert math.isfinite(out["rms_on_path_m"])


def test_evaluate_trial_of_an_empty_trial():
    arrays = {k: np.asarray(v)[:0] for k, v in trial().items()}
    out = evaluate_trial(arrays)
    assert out["samples_on"] == out["samples_off"] == 0
    assert math.isnan(out["rms_on_path_m"]) and math.isnan(out["map_effort_W"])
    assert out["pd12_series_10hz"] == []


def test_evaluate_trial_rejects_malformed_input():
    arrays = trial()
    del arrays["on_path"]
    with pytest.raises(KeyError, match="on_path"):
        evaluate_trial(arrays)
    arrays = trial()
    arrays["velocity_m_s"] = arrays["velocity_m_s"][:, 0]
    with pytest.raises(ValueError, match="velocity_m_s"):
        evaluate_trial(arrays)
    arrays = trial()
    arrays["perpendicular_error_m"] = arrays["perpendicular_error_m"][:-1]
    with pytest.raises(ValueError, match="length"):
        evaluate_trial(arrays)
