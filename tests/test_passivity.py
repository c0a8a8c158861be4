"""The passivity layer (services/common/passivity.py): observers and controllers on hand-made port
signals, an active environment made passive, the fixture's stiffness changes, the definition of
``stable``, and the contact trial on the memory bus at 0 and 500 ms within the targets."""

import math

import numpy as np
import pytest

from ddteleop import contact
from services.common.config import ConfigError
from services.common.passivity import (ChannelPort, FixturePort, PassivityConfig, damping_force,
                                       limit_displacement, touch_step_m)

DT = 1e-3


def one_port(stiffness_N_m=0.0, damping_Ns_m=0.0, seconds=2.0, controlled=False, mass_kg=0.5, push_N=None):
    """A mass pushed by a hand (``push_N(t)``) against a port, a spring and a damper
    ``f = -k x - b v`` (``b < 0``: an active element that pushes along the motion), both evaluated
    at the end of the step (implicit Euler, as the master's admittance: the discrete spring and
    damper with ``b >= 0`` are passive). The port's energy is observed by (P1), ``W = -sum f.v dt``
    (what the port absorbed), and (P4) acts on it. Returns W over time and the mass's speeds."""
    m, k, b, h = mass_kg, stiffness_N_m, damping_Ns_m, DT
    x = v = 0.0
    absorbed = 0.0
    history, speeds = [], []
    for i in range(int(seconds / h)):
        hand = push_N(i * h) if push_N else 0.0
        d = m + h * b + h * h * k
        u = 0.0
        if controlled:  # on the velocity this step would end with, and the port force there
            v_free = (m * v + h * (hand - k * x)) / d
            f_free = -k * (x + h * v_free) - b * v_free
            u, _, _ = damping_force((f_free, 0.0), (v_free, 0.0), h, absorbed, (h / d, 0.0, 0.0))
        v = (m * v + h * (hand + u - k * x)) / d
        f = -k * (x + h * v) - b * v + u
        x += h * v
        absorbed -= f * v * h
        history.append(absorbed)
        speeds.append(abs(v))
    return np.array(history), np.array(speeds)


def test_a_passive_port_is_observed_passive_and_left_alone():
    push = lambda t: 5.0 * math.sin(2 * math.pi * t)
    hist, _ = one_port(2000.0, 1.0, push_N=push, controlled=True)
    assert hist.min() >= -1e-9
    # the controller never acted: the same run without it gives the same energies
    plain, _ = one_port(2000.0, 1.0, push_N=push)
    assert np.array_equal(hist, plain)


def test_an_active_port_is_observed_active_and_made_passive():
    push = lambda t: 2.0 if t < 0.1 else 0.0  # a shove, then let go
    plain, plain_speed = one_port(0.0, -3.0, push_N=push)
    assert plain.min() < -1.0  # it feeds the motion: energy from nowhere, the speed grows
    assert plain_speed[-1] > 10 * plain_speed[200]
    held, held_speed = one_port(0.0, -3.0, push_N=push, controlled=True)
    assert held.min() >= -1e-6
    assert held_speed[-1] <= held_speed[150] + 1e-9  # no growth once the hand let go


def test_damping_force_solves_the_quadratic_and_never_pushes_harder_than_the_force():
    f, v, g = (30.0, 5.0), (0.2, 0.05), (2e-4, 0.0, 1e-4)
    fx, fy, alpha = damping_force(f, v, DT, allowed_J=0.001, mobility=g)
    assert alpha > 0
    vx, vy = v[0] + g[0] * fx + g[1] * fy, v[1] + g[1] * fx + g[2] * fy  # the velocity it causes
    assert ((f[0] + fx) * vx + (f[1] + fy) * vy) * DT == pytest.approx(0.001, rel=1e-9)
    assert math.hypot(f[0] + fx, f[1] + fy) <= math.hypot(*f)
    assert damping_force(f, (-0.2, 0.0), DT, 0.0) == (0.0, 0.0, 0.0)  # absorbing: nothing to do
    assert damping_force(f, (0.0, 0.0), DT, -1.0) == (0.0, 0.0, 0.0)  # at rest
    # a debt larger than the force can pay: capped at |f| along v
    fx, fy, _ = damping_force((10.0, 0.0), (1.0, 0.0), DT, -100.0)
    assert (fx, fy) == (-10.0, 0.0)


def test_limit_displacement_charges_the_motion_into_and_across_the_contact_force():
    force = (-50.0, 0.0)  # the environment pushes the tool to -x: the obstacle is at +x
    # 1 mm into it (0.05 J) and 2 mm across it (at most 0.1 J if friction turns the force against it)
    assert limit_displacement((1e-3, 2e-3), force, allowed_J=0.2) == (1e-3, 2e-3, 0.0)
    dx, dy, withheld = limit_displacement((1e-3, 2e-3), force, allowed_J=0.06)
    assert (dx, dy) == pytest.approx((0.4e-3, 0.8e-3))  # both scaled to the 0.06 J allowed, direction kept
    assert withheld == pytest.approx(0.15 - 0.06)
    # backing off is never withheld, and pays for motion across the force
    dx, dy, withheld = limit_displacement((-1e-3, 1e-3), force, allowed_J=0.0)
    assert (dx, dy, withheld) == (-1e-3, 1e-3, 0.0)
    # a debt: no motion into or across, a back-off of at most release_m
    dx, dy, _ = limit_displacement((1e-3, 2e-3), force, allowed_J=-0.01, hold_N=2.0, release_m=1e-5)
    assert (dx, dy) == pytest.approx((-1e-5, 0.0))
    # into a contact of stiffness k the force rises within the step: |f_e| a + k a^2 / 2 is allowed
    dx, dy, _ = limit_displacement((-1e-3, 0.0), (2.0, 0.0), allowed_J=1e-3, stiffness_N_m=5e5)
    assert 2.0 * -dx + 0.5 * 5e5 * dx * dx == pytest.approx(1e-3) and dy == 0.0
    # ... that never takes a contact of the given stiffness below hold_N (no tapping cycle)
    dx, _, _ = limit_displacement((0.0, 0.0), (-3.0, 0.0), -0.01, hold_N=2.0, release_m=1e-5, stiffness_N_m=5e5)
    assert dx == pytest.approx(-(3.0 - 2.0) / 5e5)
    assert limit_displacement((0.0, 0.0), (-1.0, 0.0), -0.01, hold_N=2.0, release_m=1e-5) == (0.0, 0.0, 0.0)


def test_friction_turning_against_the_sliding_is_bounded_by_the_controller():
    """A tool pressed on a wall with Coulomb friction: the force of the step before points against
    the previous sliding, so its perpendicular looks free; sliding along it flips the friction and
    costs mu f_n |dx| each step, which the observer counts. (P5) charges the motion across f_e at
    |f_e| |dx| and keeps W within what was allowed."""
    mu, f_n, step, k = 0.3, 50.0, 1e-4, 5e5
    w = 0.0
    friction = (0.0, mu * f_n)  # from a slide to -y before
    for _ in range(200):
        f0 = (-f_n, friction[1])
        dx, dy, _ = limit_displacement((step, 0.0), f0, w, 2.0, 2e-5, k)  # the command pushes into the wall
        friction = (0.0, -math.copysign(mu * f_n, dy)) if dy != 0.0 else (0.0, 0.0)
        f_n_after = f_n + k * dx  # the wall's stiffness along x
        f1 = (-f_n_after, friction[1])
        w -= -0.5 * ((f0[0] + f1[0]) * dx + (f0[1] + f1[1]) * dy)  # the slave's trapezoidal count
        f_n = max(f_n_after, 0.0)
        assert w >= -1e-12
    assert f_n > 2.0  # the contact is kept


def test_touch_step_is_the_step_whose_touch_costs_the_budget():
    d = touch_step_m(0.002, 0.005, 5e5)
    assert 0.5 * 5e5 * d * d == pytest.approx(0.007)
    assert touch_step_m(-0.005, 0.005, 5e5) == 0.0 and touch_step_m(-1.0, 0.005, 5e5) == 0.0


def test_channel_port_keeps_the_newest_remote_energy_and_pays_debt_first():
    port = ChannelPort()
    port.receive(0.5)
    port.receive(0.3)  # an older sample, or a reordered one: cumulative energies only grow
    assert port.remote_in_J == 0.5
    port.account(0.8)  # let out more than came in
    assert port.observed_J == pytest.approx(-0.3)
    port.account(-0.5)  # energy comes back in here: 0.3 pays the debt, 0.2 goes on
    assert port.observed_J == pytest.approx(0.0) and port.energy_in_J == pytest.approx(0.2)


def test_a_stiffness_rise_while_stretched_injects_energy_and_the_controller_takes_it_out():
    """The fixture alone on a 5 kg mass 5 cm off the path, at rest: k rises from 100 to 1000 N/m
    while the spring is stretched, and the mass is let go."""

    def run(controlled):
        port = FixturePort()
        m, b, h = 5.0, 0.0, DT  # no damping: only the controller can take the injected energy out
        x, v = 0.05, 0.0
        port.stiffness(100.0, x)  # the store V(0) = k x^2 / 2 before the rise
        k = 1000.0
        for i in range(1500):
            port.stiffness(k, x)
            d = m + h * b + h * h * k
            v_free = (m * v - h * k * x) / d
            u = 0.0
            if controlled:
                u, _, _ = damping_force((-k * (x + h * v_free), 0.0), (v_free, 0.0), h, port.observed_J,
                                        (h / d, 0.0, 0.0))
            v = (m * v + h * (u - k * x)) / d
            x_next = x + h * v
            port.account(-k * x_next * v * h, -u * v * h)
            x = x_next
            lowest = port.observed_J if i == 0 else min(lowest, port.observed_J)
        return port, lowest, 0.5 * m * v * v + 0.5 * k * x * x

    plain, plain_low, plain_energy = run(False)
    assert plain.stiffness_injected_J == pytest.approx(0.5 * 900.0 * 0.05 ** 2, rel=0.01)  # 1.125 J
    assert plain_low < -1.0  # the spring gave back more than it ever absorbed
    held, held_low, held_energy = run(True)
    assert held_low >= -0.01
    assert held.dissipated_J > 1.0
    assert held_energy <= 0.5 * 100.0 * 0.05 ** 2 + 0.01  # no more than the spring held before the rise


def test_stable_is_a_bound_on_speed_and_on_growth():
    t = np.arange(0, 6, DT)
    decaying = 0.05 * np.exp(-t) * np.sin(20 * t)
    growing = 0.001 * np.exp(0.5 * t) * np.sin(20 * t)
    steady = 0.02 * np.sin(20 * t)
    vel = lambda a: np.column_stack([a, np.zeros_like(a)])
    assert contact.stable(t, vel(decaying), 1.0)
    assert contact.stable(t, vel(steady), 1.0)
    assert not contact.stable(t, vel(growing), 1.0)
    assert not contact.stable(t, vel(np.full_like(t, 0.6)), math.inf)  # too fast, contact or not


def test_config_rejects_an_unknown_method_and_impossible_values():
    with pytest.raises(ConfigError, match="method"):
        PassivityConfig(method="energy-ish")
    with pytest.raises(ConfigError, match="device_force_max_N"):
        PassivityConfig(device_force_max_N=0.0)
    from ddteleop.config import load_config

    assert load_config(None, ['passivity.method="off"']).passivity.method == "off"
    assert load_config().passivity == PassivityConfig()


@pytest.mark.parametrize("delay_ms", [0.0, 500.0])
def test_contact_trial_on_the_memory_bus_stays_within_the_targets(delay_ms):
    r = contact.run_contact_trial(contact.contact_overrides(delay_ms, "tdpa", seconds=6.5))
    assert r["contact_s"] > 2.5  # it did push into the obstacle, for most of the trial
    assert r["master_speed_max_m_s"] < contact.SPEED_MAX_M_S
    assert r["contact_force_p99_N"] < contact.FORCE_P99_MAX_N
    assert r["stable"]
    assert r["rendered_over_measured"] > 0.0
    # passive: the touch (whose force comes only after the step) is bounded by (P7), the sliding
    # against friction by (P5)
    assert r["energy_min_J"] >= contact.ENERGY_MIN_J
    p = r["passivity"]
    assert p["slave"]["observed_min_J"] >= contact.ENERGY_MIN_J
    assert p["master"]["observed_min_J"] >= contact.ENERGY_MIN_J
