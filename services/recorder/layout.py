"""The viewer layout of a trial's recording: one blueprint, sent once when the recording opens.

Left: the 2D task view (path, obstacles, master and slave with trails, hand / guidance / contact force
vectors) over the slave's 3D scene, with the recorder's events (sequence gaps, trial state) in a tab.
Middle: the assistance (k⊥, p_I and α, the evidence w_I, w_T and Δw, T_P and I_P). Right: forces
(with the passivity controllers' forces), next to them the passivity layer's energies (each port's
observer, what each controller dissipated, what the k⊥ changes injected), the decision z under
them, errors, delay and loop timing, and the watchdogs' holds (the slave's on a silent master, the
master's on silent feedback and assistance). Every time series shares the
``send_time`` timeline, so the decision state lines up with the forces.
"""

from __future__ import annotations

import numpy as np
import rerun.blueprint as rrb

from services.common import wire

from .batch import SEND_TIME


def paths(session: str) -> dict:
    """Entity roots of one session's recording (see docs/recorder.md)."""
    base = f"ddteleop/{session}"
    return {
        "base": base,
        "task": f"{base}/task",
        "scene": f"{base}/scene",
        "recorder": f"{base}/recorder",
        "config": f"{base}/config",
        "stream": lambda stream: f"{base}/{stream}",
    }


def _series(name: str, entities: list[str]) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(name=name, origin="/", contents=[f"/{e}" for e in entities],
                              plot_legend=rrb.PlotLegend(corner="LeftTop", visible=True))


def _task_bounds(task):
    """The 2D view's bounds: the task's path and obstacles with a margin (display y is flipped)."""
    if task is None:
        return None
    pts = np.asarray(task.points_m, dtype=float)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    for o in task.obstacles:
        lo = np.minimum(lo, np.asarray(o.center_m) - o.radius_m)
        hi = np.maximum(hi, np.asarray(o.center_m) + o.radius_m)
    margin = 0.08 * float(max(hi - lo))
    return rrb.VisualBounds2D(x_range=[lo[0] - margin, hi[0] + margin], y_range=[-hi[1] - margin, -lo[1] + margin])


def _eye(scene):
    """A camera behind the arm's base, a little to the side and above, looking at the task: the task's
    y (world +x) points away from it and its x (world -y) to the right, as in the 2D view."""
    frame = (scene or {}).get("task_frame")
    if not frame:
        return None
    x, y, z = frame["origin_m"]
    return rrb.EyeControls3D(position=[x - 1.15, y - 0.55, z + 0.9], look_target=[x - 0.1, y, z + 0.05],
                             eye_up=[0, 0, 1])


def blueprint(session: str, task=None, scene: dict | None = None) -> rrb.Blueprint:
    p = paths(session)
    s = p["stream"]
    m, a, fb = s("master/state"), s("assist/state"), s("slave/feedback")
    rec = p["recorder"]

    task_view = rrb.Spatial2DView(name="task (top view, y up)", origin=f"/{p['task']}", visual_bounds=_task_bounds(task))
    scene_view = rrb.Spatial3DView(name="slave scene", origin=f"/{p['scene']}", eye_controls=_eye(scene))
    events = rrb.TextLogView(name="events: gaps, trial", origin="/",
                             contents=[f"/{rec}/gaps", f"/{rec}/events", f"/{s('launcher/trial')}/reason"])

    assistance = rrb.Vertical(
        _series("stiffness k⊥ (N/m)", [f"{m}/stiffness_N_m", f"{a}/stiffness_N_m"]),
        _series("p_I and α", [f"{a}/p_interaction", f"{a}/alpha"]),
        _series("evidence w_I, w_T, Δw", [f"{a}/w_interaction", f"{a}/w_task", f"{a}/delta_w"]),
        _series("T_P and I_P", [f"{a}/task_performance", f"{a}/interaction_performance"]),
        name="assistance",
    )
    decision = rrb.StateTimelineView(name="decision z (T task, I interaction) and trial state", origin="/",
                                     contents=[f"/{a}/decision", f"/{s('launcher/trial')}/state"])
    signals = rrb.Vertical(
        _series("forces (N)", [f"{m}/operator_force_perp_N", f"{m}/assistance_force_perp_N",
                               f"{m}/hand_force_N", f"{m}/contact_force_N", f"{m}/passivity_force_N",
                               f"{m}/fixture_passivity_force_N"]),
        _series("passivity: observed and dissipated energy (J)", [
            f"{m}/channel_observed_J", f"{fb}/channel_observed_J", f"{m}/fixture_observed_J",
            f"{m}/channel_dissipated_J", f"{fb}/channel_dissipated_J", f"{m}/fixture_dissipated_J",
            f"{m}/stiffness_injected_J"]),
        decision,
        _series("errors (m)", [f"{m}/perpendicular_error_m", f"{fb}/tracking_error_m"]),
        _series("delay and loop timing (ms): each service's heartbeat lateness", [
            f"{rec}/injected_delay_ms/**", f"{m}/tick_late_ms", f"{rec}/lag_ms",
            *(f"{s(wire.heartbeat_stream(service))}/tick_late_ms" for service in wire.HEARTBEAT_SERVICES)]),
        _series("watchdog holds (1: held)", [f"{fb}/holding", f"{m}/feedback_holding", f"{m}/assist_holding"]),
        row_shares=[3, 2, 1, 2, 2, 1],
        name="signals",
    )
    left = rrb.Vertical(task_view, rrb.Tabs(scene_view, events, name="scene and events"), row_shares=[3, 2])
    return rrb.Blueprint(
        rrb.Horizontal(left, assistance, signals, column_shares=[4, 3, 3]),
        rrb.TimePanel(timeline=SEND_TIME, state="collapsed", play_state="following"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=True,
    )
