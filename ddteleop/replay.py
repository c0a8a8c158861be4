"""``ddteleop replay DIR/recording.rrd``: re-run the assistance core on the recorded master state.

Reads ``master/state`` and ``assist/state`` back from the recording with Rerun's own reader, feeds the
recorded master samples through a fresh ``AssistCore`` built from the trial's configuration (the
``config`` of ``metrics.json`` beside the recording, else the configuration flags given), and
reports the largest difference between the replayed k⊥ and the recorded one. The core is pure and
deterministic, so the two agree to floating-point tolerance; a difference means the record or the
code changed.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from .config_args import add_config_args, config_from_args

TOLERANCE_N_M = 1e-6


def add_replay_args(p) -> None:

    p.add_argument("recording", help="a trial's recording.rrd")
    add_config_args(p)
    p.add_argument("--recording-session", dest="replay_session", help="session inside the recording (default: its only one)")
    p.add_argument("--json", metavar="FILE", help="also write the result as JSON")


def dd_config_for(recording: Path, args):
    """The DD and window parameters of the recorded trial."""
    from services.assist.dd import DDParams
    from services.assist.measures import MeasuresConfig
    from services.common.config import build

    metrics = recording.parent / "metrics.json"
    if metrics.is_file() and not (args.config or args.overrides):
        cfg = json.loads(metrics.read_text())["config"]
        return build(DDParams, cfg["dd"], "dd"), build(MeasuresConfig, cfg["measures"], "measures"), str(metrics)

    config = config_from_args(args)
    return config.dd, config.measures, "configuration flags"


def replay(recording: Path, dd_params, measures, session=None) -> dict:
    from services.assist.core import AssistCore
    from services.recorder.readback import Recording

    rec = Recording(recording)
    master = rec.columns("master/state", session)
    assist = rec.columns("assist/state", session)
    if len(master["t_ns"]) == 0:
        raise ValueError(f"{recording} has no master/state samples")
    core = AssistCore(dd_params, measures)
    replayed = []
    for t, e, f_op, f_a in zip(master["t_ns"], master["perpendicular_error_m"], master["operator_force_perp_N"],
                               master["assistance_force_perp_N"]):
        state = core.add_sample(int(t) * 1e-9, float(e), float(f_op), float(f_a))
        if state is not None:
            replayed.append(state.stiffness_N_m)
    # the assist node publishes its prior once at the start (window_samples 0), then one state per window
    recorded = assist["stiffness_N_m"][np.asarray(assist["window_samples"]) > 0]
    n = min(len(recorded), len(replayed))
    diff = np.abs(np.asarray(recorded[:n]) - np.asarray(replayed[:n])) if n else np.zeros(0)
    return {
        "recording": str(recording),
        "master_samples": int(len(master["t_ns"])),
        "recorded_steps": int(len(recorded)),
        "replayed_steps": int(len(replayed)),
        "compared_steps": int(n),
        "max_abs_difference_N_m": float(diff.max()) if n else math.nan,
        "tolerance_N_m": TOLERANCE_N_M,
    }


def main(args) -> int:
    path = Path(args.recording)
    if not path.is_file():
        print(f"ddteleop replay: no recording at {path}", file=sys.stderr)
        return 2
    dd_params, measures, source = dd_config_for(path, args)
    result = replay(path, dd_params, measures, args.replay_session)
    result["parameters_from"] = source
    ok = (result["compared_steps"] > 0 and result["max_abs_difference_N_m"] <= TOLERANCE_N_M
          and abs(result["recorded_steps"] - result["replayed_steps"]) <= 1)
    result["equal"] = bool(ok)
    print(f"replayed {result['replayed_steps']} DD steps from {result['master_samples']} master samples "
          f"(recorded {result['recorded_steps']}); largest |Δk⊥| = {result['max_abs_difference_N_m']:.3g} N/m "
          f"-> {'equal' if ok else 'DIFFERENT'} (tolerance {TOLERANCE_N_M:g} N/m; parameters from {source})")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0 if ok else 1
