"""Evaluation measures of Sec. 5.2 on one trial's 1 kHz samples: RMS, internal force, PD, MAP_T, DTW.

Forces are the 1-DOF perpendicular components (partner 1: the operator, partner 2: the assistance,
i.e. the fixture in the DD conditions and the expert partner in Ha) except for the power-based
effort, which uses the planar force vectors. A measure over an empty selection (no samples on or
off the path, or no sample with a defined PD) is NaN: "not measured", never a crash.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from dtaidistance import dtw

from services.assist.measures import internal_force_array
from services.common.config import ConfigError, require_positive


@dataclass(frozen=True)
class EvaluationConfig:
    """Sample rate of the trial arrays and the rate of the series kept for DTW."""

    sample_rate_hz: float = 1000.0
    series_rate_hz: float = 10.0  # DTW is O(N^2): 10 Hz keeps a 1-2 min trial at ~10^3 points

    def __post_init__(self):
        require_positive("sample_rate_hz", self.sample_rate_hz)
        require_positive("series_rate_hz", self.series_rate_hz)
        if self.series_rate_hz > self.sample_rate_hz:
            raise ConfigError("series_rate_hz", f"must be <= sample_rate_hz ({self.sample_rate_hz})")

    @property
    def downsample_factor(self) -> int:
        return max(1, round(self.sample_rate_hz / self.series_rate_hz))


def _select(values, mask) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    if mask is None:
        return values
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != values.shape[:1]:
        raise ValueError(f"mask of shape {mask.shape} does not fit values of shape {values.shape}")
    return values[mask]


def _mean(values: np.ndarray) -> float:
    return float(np.mean(values)) if values.size else float("nan")


def rms_error(perpendicular_error_m, mask=None) -> float:
    """Eq. 14. ``x_n`` is the closest path point, so ``x_n - x_m`` is the perpendicular error."""
    e = _select(perpendicular_error_m, mask)
    return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")


def mean_internal_force(f_operator_perp_N, f_assist_perp_N, mask=None) -> float:
    """Mean ``|f_i|`` (eq. 12) over the selected samples: the disagreement of Sec. 5.2.2."""
    fi = internal_force_array(f_operator_perp_N, f_assist_perp_N)
    return _mean(np.abs(_select(fi, mask)))


def physical_dominance(f1, f2) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample ``(PD12, PD21)`` of eqs. 15-16 for 1-DOF forces.

    ``f_i1`` is eq. 12 with partner 1 as the operator; ``f_e1 = f1 - f_i1``, ``f_e2 = f2 + f_i1``
    (``f_i2 = -f_i1``) and ``f_sum = f1 + f2``. Where ``f_sum = 0`` (no force, or exactly equal
    opposing forces) nobody moves the object and dominance is undefined: those samples are NaN,
    and the means below leave them out.
    """
    f1 = np.asarray(f1, dtype=float)
    f2 = np.asarray(f2, dtype=float)
    fi1 = internal_force_array(f1, f2)
    f_sum = f1 + f2
    defined = f_sum != 0.0
    safe = np.where(defined, f_sum, 1.0)
    pd12 = np.where(defined, (f1 - fi1) / safe, np.nan)
    pd21 = np.where(defined, (f2 + fi1) / safe, np.nan)
    return pd12, pd21


def _nanmean(values: np.ndarray) -> float:
    values = values[~np.isnan(values)]
    return float(np.mean(values)) if values.size else float("nan")


def pd_diff(f1, f2, mask=None) -> float:
    """``|mean PD12 - mean PD21|`` over the selected samples with a defined PD."""
    pd12, pd21 = physical_dominance(f1, f2)
    return abs(_nanmean(_select(pd12, mask)) - _nanmean(_select(pd21, mask)))


def map_effort(velocity_m_s, f1_N, f2_N, mask=None) -> float:
    """Eq. 17: ``MAP_T = mean|v . f1| + mean|v . f2|`` (W), planar vectors of shape (N, 2)."""
    v = np.asarray(velocity_m_s, dtype=float)
    f1 = np.asarray(f1_N, dtype=float)
    f2 = np.asarray(f2_N, dtype=float)
    for name, a in (("velocity_m_s", v), ("f1_N", f1), ("f2_N", f2)):
        if a.ndim != 2 or a.shape[1] != 2:
            raise ValueError(f"{name} must have shape (N, 2), got {a.shape}")
    p1 = np.abs(np.einsum("ij,ij->i", v, f1))
    p2 = np.abs(np.einsum("ij,ij->i", v, f2))
    return _mean(_select(p1, mask)) + _mean(_select(p2, mask))


def downsample(series, factor: int) -> np.ndarray:
    """Means of consecutive windows of ``factor`` samples (the last window may be shorter).

    NaNs are left out of a window's mean; a window of NaNs alone stays NaN.
    """
    if int(factor) != factor or factor < 1:
        raise ValueError(f"factor must be a positive integer, got {factor!r}")
    x = np.asarray(series, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"series must be 1-D, got shape {x.shape}")
    if x.size == 0:
        return x.copy()
    starts = np.arange(0, x.size, int(factor))
    valid = ~np.isnan(x)
    sums = np.add.reduceat(np.where(valid, x, 0.0), starts)
    counts = np.add.reduceat(valid.astype(float), starts)
    out = np.full(starts.size, np.nan)
    np.divide(sums, counts, out=out, where=counts > 0)
    return out


def dtw_distance(a, b) -> float:
    """DTW distance (dtaidistance) of two 1-D series; NaN entries (undefined samples) are dropped.

    Meant for downsampled series (see :func:`downsample`): DTW is O(len(a) len(b)).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a, b = a[~np.isnan(a)], b[~np.isnan(b)]
    if a.size == 0 or b.size == 0:
        return float("nan")
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    try:
        # the C implementation: ~500x faster than dtaidistance's default pure-Python loop
        d = float(dtw.distance(a, b, use_c=True))
    except Exception:  # C extension unavailable on this install
        d = math.inf
    # some dtaidistance builds return inf from C on degenerate (single-sample) series
    return d if math.isfinite(d) else float(dtw.distance(a, b))


TRIAL_FIELDS = {
    "perpendicular_error_m": 1,
    "on_path": 1,
    "operator_force_perp_N": 1,
    "assistance_force_perp_N": 1,
    "velocity_m_s": 2,
    "hand_force_N": 2,
    "assistance_force_N": 2,
}


def evaluate_trial(arrays: dict, config: EvaluationConfig | None = None) -> dict:
    """All Sec. 5.2 measures of one trial, on and off the path, as a flat dict.

    ``arrays`` holds equal-length arrays named as in ``TRIAL_FIELDS``. Keys ending in ``_on`` /
    ``_off`` are over the on-path / off-path samples (``on_path`` mask); the others over all.
    """
    config = config or EvaluationConfig()
    data = {}
    for name, ndim in TRIAL_FIELDS.items():
        if name not in arrays:
            raise KeyError(f"trial arrays lack {name!r}")
        a = np.asarray(arrays[name], dtype=bool if name == "on_path" else float)
        if a.ndim != ndim or (ndim == 2 and a.shape[1] != 2):
            raise ValueError(f"{name} must have shape {'(N,)' if ndim == 1 else '(N, 2)'}, got {a.shape}")
        data[name] = a
    lengths = {len(a) for a in data.values()}
    if len(lengths) != 1:
        raise ValueError(f"trial arrays differ in length: { {k: len(v) for k, v in data.items()} }")

    on = data["on_path"]
    off = ~on
    e = data["perpendicular_error_m"]
    f1, f2 = data["operator_force_perp_N"], data["assistance_force_perp_N"]
    pd12, _ = physical_dominance(f1, f2)
    return {
        "rms_on_path_m": rms_error(e, on),
        "rms_off_path_m": rms_error(e, off),
        "internal_force_on_N": mean_internal_force(f1, f2, on),
        "internal_force_off_N": mean_internal_force(f1, f2, off),
        "pd12_on": _nanmean(pd12[on]),
        "pd12_off": _nanmean(pd12[off]),
        "pd_diff": pd_diff(f1, f2),
        "pd_diff_on": pd_diff(f1, f2, on),
        "pd_diff_off": pd_diff(f1, f2, off),
        "map_effort_W": map_effort(data["velocity_m_s"], data["hand_force_N"], data["assistance_force_N"]),
        "samples_on": int(on.sum()),
        "samples_off": int(off.sum()),
        "pd12_series_10hz": downsample(pd12, config.downsample_factor).tolist(),
    }
