"""The slave's parameters, apart from the simulation so that reading a configuration (every
service does) does not load PyBullet."""

from __future__ import annotations

import math
from dataclasses import dataclass

from services.common.config import (
    ConfigError,
    require_choice,
    require_int,
    require_non_negative,
    require_positive,
    require_range,
)

from .robot import ROBOTS


def _require_interval(name: str, value) -> None:
    if not (isinstance(value, tuple) and len(value) == 2):
        raise ConfigError(name, f"must be a pair (low, high), got {value!r}")
    for v in value:
        require_range(name, v, -1.0, 1.0)
    if not value[0] < value[1]:
        raise ConfigError(name, f"needs low < high, got {value!r}")


@dataclass(frozen=True)
class SlaveConfig:
    physics_rate_hz: float = 240.0  # PyBullet's default step; its contact parameters are tuned for it
    robot: str = "kuka_iiwa"
    table_height_m: float = 0.70  # world z of the table top
    table_size_m: tuple[float, float] = (1.2, 1.0)  # world x, y; the arm stands at the world origin
    task_origin_m: tuple[float, float] = (0.55, 0.0)  # world x, y of the task-frame origin, on the table
    task_yaw_rad: float = -math.pi / 2  # task x = world -y, task y = world +x: seen from behind the arm
    tool_height_m: float = 0.015  # tip centre above the table top
    tool_length_m: float = 0.12  # flange face to the end of the rod
    tool_radius_m: float = 0.002  # a stylus: the operator steers the tool as (nearly) a point
    joint_force_limits_N_m: tuple[float, ...] = ()  # () -> the arm's rated torques (robot.py)
    position_gain: float = 1.0  # PyBullet POSITION_CONTROL gains: 1 -> reach the joint target in one step
    velocity_gain: float = 1.0
    ik_iterations: int = 1  # per physics step, from the measured posture (see docs/slave.md)
    ik_damping: float = 1e-3  # damped least squares; PyBullet's default 0.1 lags by millimetres
    null_space_gain: float = 0.05  # share of the posture error to the rest posture removed per pull
    null_space_rate_hz: float = 10.0  # how often the elbow is pulled back (it drifts ~0.04 rad per loop)
    obstacle_height_m: float = 0.04
    contact_stiffness_N_m: float = 1.0e5  # per contact point; a stiff obstacle (0 -> Bullet rigid: jitters)
    contact_damping_N_s_m: float = 1.0e3
    friction: float = 0.3  # tool-obstacle Coulomb coefficient
    workspace_x_m: tuple[float, float] = (-0.18, 0.18)  # commands are clamped to this box (task frame)
    workspace_y_m: tuple[float, float] = (-0.14, 0.14)
    max_command_speed_m_s: float = 0.5  # the applied target never moves faster: no jumps on resume
    # node: hold when no fresh command arrived for this long beyond what the command link's jitter
    # can hold back: 20 master periods (Franka's interface stops after ~20 lost 1 ms packets, UR's
    # external control after a 20 ms receive timeout, dVRK's watchdog is 30 ms)
    command_timeout_s: float = 0.02
    links_rate_hz: float = 30.0  # node: slave/links rate (display only); 0 -> not published
    solver_iterations: int = 50  # PyBullet's default

    def __post_init__(self):
        require_range("physics_rate_hz", self.physics_rate_hz, 60.0, 2000.0)
        require_choice("robot", self.robot, set(ROBOTS))
        require_range("table_height_m", self.table_height_m, 0.0, 2.0)
        if not (isinstance(self.table_size_m, tuple) and len(self.table_size_m) == 2):
            raise ConfigError("table_size_m", f"must be a pair, got {self.table_size_m!r}")
        for v in self.table_size_m:
            require_range("table_size_m", v, 0.3, 5.0)
        if not (isinstance(self.task_origin_m, tuple) and len(self.task_origin_m) == 2):
            raise ConfigError("task_origin_m", f"must be a pair, got {self.task_origin_m!r}")
        for v in self.task_origin_m:
            require_range("task_origin_m", v, -1.0, 1.0)
        require_range("task_yaw_rad", self.task_yaw_rad, -2 * math.pi, 2 * math.pi)
        require_range("tool_radius_m", self.tool_radius_m, 1e-3, 0.03)
        require_range("tool_height_m", self.tool_height_m, self.tool_radius_m + 1e-3, 0.2)
        require_range("tool_length_m", self.tool_length_m, 2 * self.tool_radius_m + 0.01, 0.4)
        if not isinstance(self.joint_force_limits_N_m, tuple):
            raise ConfigError("joint_force_limits_N_m", "must be a tuple of torques")
        if self.joint_force_limits_N_m:
            n = ROBOTS[self.robot].arm_joints
            if len(self.joint_force_limits_N_m) != n:
                raise ConfigError("joint_force_limits_N_m", f"needs {n} values for {self.robot}, "
                                  f"got {len(self.joint_force_limits_N_m)}")
            for v in self.joint_force_limits_N_m:
                require_positive("joint_force_limits_N_m", v)
        require_range("position_gain", self.position_gain, 1e-3, 1.0)
        require_range("velocity_gain", self.velocity_gain, 0.0, 1.0)
        require_int("ik_iterations", self.ik_iterations, 1, 200)
        require_range("ik_damping", self.ik_damping, 1e-6, 1.0)
        require_range("null_space_gain", self.null_space_gain, 0.0, 1.0)
        require_range("null_space_rate_hz", self.null_space_rate_hz, 0.1, self.physics_rate_hz)
        require_range("obstacle_height_m", self.obstacle_height_m, self.tool_height_m, 0.5)
        require_non_negative("contact_stiffness_N_m", self.contact_stiffness_N_m)
        require_non_negative("contact_damping_N_s_m", self.contact_damping_N_s_m)
        require_range("friction", self.friction, 0.0, 2.0)
        _require_interval("workspace_x_m", self.workspace_x_m)
        _require_interval("workspace_y_m", self.workspace_y_m)
        require_positive("max_command_speed_m_s", self.max_command_speed_m_s)
        require_positive("command_timeout_s", self.command_timeout_s)
        require_range("links_rate_hz", self.links_rate_hz, 0.0, self.physics_rate_hz)
        require_int("solver_iterations", self.solver_iterations, 1, 1000)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.physics_rate_hz

    @property
    def force_limits_N_m(self) -> tuple[float, ...]:
        return tuple(float(v) for v in (self.joint_force_limits_N_m or ROBOTS[self.robot].joint_force_limits_N_m))


