"""Time Domain Passivity Approach (TDPA) for the delayed master-slave channel and the fixture.

A pure core: plain floats, no clock, no I/O. The master and slave nodes own one port each and
exchange their input energies with the samples they already send (``master/command`` and
``slave/feedback``, field ``energy_in_J``), so the same code runs on both buses.

**Passivity observer of a port** (Hannaford & Ryu 2002). With ``P(k)`` the power entering a
network at a port at sample ``k`` and ``dt`` the sample period, split into what goes in and what
comes out,

    E_in(k)  = sum_j max(P(j), 0) dt,     E_out(k) = sum_j max(-P(j), 0) dt           (P1)

A one-port is passive iff ``E_in(k) - E_out(k) >= 0`` for every ``k`` (with no initial store).

**The delayed channel as a two-port** (the time delay power network, Artigas et al. 2011; the
energy exchange over a time-varying delay, Ryu, Artigas & Preusche 2010). The channel between the
master and the slave is passive if no port lets out more energy than has entered at the other
side, as known there through the delay: with ``E_in,m`` sent along with each command and
``E_in,s`` along with each feedback sample,

    W_s(k) = E_in,m(k - d_c) + R_s(k) - E_out,s(k) >= 0    (slave port, d_c: command delay)    (P2)
    W_m(k) = E_in,s(k - d_f) + R_m(k) - E_out,m(k) >= 0    (master port, d_f: feedback delay)  (P3)

(``R``: energy that came back in at the same port while its W was negative, kept there to pay the
debt rather than sent on; see below.)

Each side knows the other's input energy only as the newest value received (cumulative and
non-decreasing, so a lost or reordered sample only makes the bound more conservative: the
maximum seen is kept). The energies are split *per port* so no sum over the round trip is
needed, and neither delay needs to be known or constant.

**Passivity controllers.** A port with impedance causality (flow in, force out: the master, which
receives the contact force and moves) gets a series controller that adds a damping force at the
port (Hannaford & Ryu 2002):

    f'(k) = f(k) - alpha(k) v(k),   alpha(k) = (f(k).v(k) dt - W(k)) / (|v(k)|^2 dt)     (P4)

applied only when ``f.v dt`` (what the port would let out this sample) exceeds what the observer
allows. The master's admittance moves under the controller's own force within the sample; the
controller takes that into account (``damping_force``: ``v`` is the velocity the admittance would
reach, and (P4) becomes a quadratic in ``alpha``). ``|alpha v|`` is capped so that ``|f'| <= |f|``:
the controller never pushes harder than the force it corrects. A port with admittance causality
(force in, motion out: the slave, which receives a position command and measures the contact
force) gets a parallel controller that changes the motion it passes on, here as a displacement ``dx`` per
sample, against the measured force ``f_e`` (the environment's push on the tool, from the step
before). With ``u = f_e / |f_e|``, ``a = dx.u`` (> 0: backing off) and ``p = dx - a u`` (across
``f_e``), the work the step may do against the environment is bounded by

    c(dx) = |f_e| (|p| + a-) + k_t a-^2 / 2 - (|f_e| a+ - k_t a+^2 / 2)                    (P5)

(``a- = max(-a, 0)`` into the force, ``a+ = max(a, 0)`` backing off, ``k_t`` the contact's
stiffness, ``touch_stiffness_N_m``: the force rises within a step into the contact, and falls
within one backing off, to 0 at most), and when ``c(dx) > W(k)`` the backing off is kept and the
rest scaled down, ``dx' = a+ u + s (p - a- u)`` with ``s`` such that ``c(dx') = W(k)``. Along
``f_e`` alone (``p = 0``) and without the force's change within the step (``k_t = 0``) this is
Hannaford & Ryu's parallel controller, ``-f_e.dx' = W``. The part across
``f_e`` is charged at ``|f_e| |p|``, the most it can cost, not at ``-f_e.p = 0``: with friction the
force of the step before points against the sliding before, so its perpendicular looks free, but
sliding there turns the friction against the new motion within the step (a zig-zag along the
obstacle that the observer counts at about ``mu f_n |p|`` a step).

The slave's observer counts the target's motion against the contact force trapezoidally over the
step, ``-(f_e(k) + f_e(k+1))/2 . dx``, so a touch counts the energy it stored in the contact (a
force that only appears after the step would hide it). A touch is the one thing (P5) cannot
foresee: it makes W_s dip below 0 by about ``k d^2 / 2`` for a step ``d`` into an obstacle of
stiffness ``k``. Out of contact the step the slave's catch-up adds to the commanded motion is
therefore bounded so that a touch would cost no more than the budget plus ``touch_energy_J``:

    |dx| <= |v_cmd| T + min(catch_up dt, max(catch_up_min dt, d_t - |v_cmd| T)),
    d_t = sqrt(2 (W(k) + E_t) / k_t)                                                       (P7)

(``touch_step_m``; ``T``: for a target on its command, ``dt`` plus the master's period, the
master's whole motion between two steps, as the newest command at a step can be one master period
newer than at the step before; for a target behind it, ``dt``), with ``k_t =
touch_stiffness_N_m`` the stiffness a touch shows, ``2 c / d^2``
(``c`` the touch's count; measured on the contact trial's touches; a touch's own count is no
estimate to learn from on line: the tip's lag behind its target adds force to a step of any
length). The commanded motion itself is never held back out of contact (the slave follows the
operator's own pace there), so a touch faster than ``d_t`` per step costs more. With W < 0, (P5)
backs the target off (slowly,
``release_speed_m_s``, never below a light contact, ``contact_hold_N``, at the stiffness ``k_t``)
and the energy the contact gives back pays the debt at the port where it left (``repaid_J``)
instead of going on to the master, where it would be counted a second time. The withheld
displacement is not lost: the next sample's ``dx`` is measured from where the slave's target
really is to the newest command, so the slave catches up with the master as soon as the energy
the master puts in allows it (passivity-preserving drift compensation), at no more than the
commanded speed plus ``catch_up_speed_m_s``.

**The guidance fixture as a one-port.** The fixture ``f_a = -k_perp x_perp`` is a spring whose
stiffness the DD model changes. With ``k`` constant it is passive: it gives back at most the energy
it absorbed plus its initial store ``V = k x^2 / 2``. A stiffness that rises while the spring is
stretched adds ``(k' - k) x^2 / 2`` to its store with no work done on it: energy from nowhere,
which the spring then pushes into the master. Its observer is (P1) on the work the master does on
the fixture, ``-f_a . dx``, plus what its controller dissipated,

    W_a(k) = V(0) + sum_j (-f_a(j) . dx(j)) + D_a(k) >= 0                                (P6)

and its controller is (P4) at the same port (``damping_force`` with the fixture's force: a damping
force along the master's velocity, at most ``|f_a|``). ``stiffness_injected_J`` is the energy the
stiffness changes put in, ``sum (k' - k) x^2 / 2`` (negative when the stiffness drops while
stretched): shown, not used by the controller.

``method = "off"`` keeps every observer running (the energies are still measured and published)
and turns every controller off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from services.common.config import ConfigError, require_choice, require_non_negative, require_range

METHODS = ("tdpa", "off")


@dataclass(frozen=True)
class PassivityConfig:
    """``[passivity]``: the TDPA layer of the master-slave channel and the fixture."""

    method: str = "tdpa"  # "tdpa": observers and controllers; "off": observers only, today's rendering
    # with "tdpa" the master renders contact_force_gain x the slave's contact force, capped only by
    # the device's force limit, not low-passed; with "off" master.contact_force_* apply
    contact_force_gain: float = 1.0
    # the master device's own force limit (its actuators), not a value of the paper: an
    # admittance-type device of the DeKiFeD class; a haptic device's rating, not a stability tuning
    device_force_max_N: float = 100.0
    fixture: bool = True  # the fixture's observer and controller (the k_perp changes)
    # with "tdpa" the slave's target moves at most (|commanded velocity| + this) x dt per physics
    # step: it makes up withheld motion, and a jump of the command (jitter releases commands in
    # bunches, a resumed master), at this speed, not in the rate-limit jumps that strike a contact
    # harder than the master ever moved
    catch_up_speed_m_s: float = 0.05
    # after a touch (the slave's W < 0) the target backs off at most this fast, while the contact
    # force is above contact_hold_N: the touch's excess is released, the contact is kept
    release_speed_m_s: float = 0.005
    contact_hold_N: float = 2.0
    # out of contact the catch-up is bounded so that the step it makes could touch an obstacle of
    # touch_stiffness_N_m for no more than the slave's W plus touch_energy_J (touch_step_m, P7): a
    # touch stores energy the observer only sees after the step, ~ k d^2 / 2 for a step d; but
    # never below catch_up_min_speed_m_s, so a target that lags a master faster than that bound
    # still catches up. 0 J: the catch-up may touch only for what the master put in (more lets a
    # lagging slave catch up faster, at that much below 0 per touch); 5e5 N/m: about the stiffest
    # of the contact trial's touches (2 c / d^2: 2.5e5-5.5e5 N/m, the tool on SlaveConfig's
    # obstacle contact), also the stiffness (P5) prices a step into a contact at
    touch_energy_J: float = 0.0
    touch_stiffness_N_m: float = 5.0e5
    catch_up_min_speed_m_s: float = 0.005

    def __post_init__(self):
        require_choice("method", self.method, METHODS)
        require_non_negative("contact_force_gain", self.contact_force_gain)
        require_range("device_force_max_N", self.device_force_max_N, 1.0, 500.0)  # the wire's force range
        require_range("catch_up_speed_m_s", self.catch_up_speed_m_s, 0.0, 1.0)
        require_range("release_speed_m_s", self.release_speed_m_s, 0.0, 1.0)
        require_range("contact_hold_N", self.contact_hold_N, 0.0, 500.0)
        require_range("touch_energy_J", self.touch_energy_J, 0.0, 1.0)
        require_range("touch_stiffness_N_m", self.touch_stiffness_N_m, 1.0, 1e8)
        require_range("catch_up_min_speed_m_s", self.catch_up_min_speed_m_s, 0.0, self.catch_up_speed_m_s)
        if not isinstance(self.fixture, bool):
            raise ConfigError("fixture", "must be true or false")

    @property
    def active(self) -> bool:
        return self.method == "tdpa"


class ChannelPort:
    """One side of the delayed channel: observer (P1)-(P3) and the energies it reports.

    ``energy_in_J`` (what entered the channel here and is sent to the other side), ``energy_out_J``
    (what left it here), ``remote_in_J`` (the other side's ``energy_in_J``, newest received),
    ``repaid_J`` (energy that entered here while W < 0 and was kept to pay this port's debt instead
    of being sent on), ``dissipated_J`` (what this port's controller took out or withheld).
    """

    __slots__ = ("energy_in_J", "energy_out_J", "remote_in_J", "repaid_J", "dissipated_J")

    def __init__(self):
        self.energy_in_J = 0.0
        self.energy_out_J = 0.0
        self.remote_in_J = 0.0
        self.repaid_J = 0.0
        self.dissipated_J = 0.0

    def receive(self, remote_energy_in_J: float) -> None:
        """The other side's input energy as a sample brought it (cumulative: keep the largest)."""
        if remote_energy_in_J > self.remote_in_J:
            self.remote_in_J = remote_energy_in_J

    @property
    def observed_J(self) -> float:
        """W = E_in,remote + repaid - E_out (P2, P3): >= 0 while this side lets out no more than came in."""
        return self.remote_in_J + self.repaid_J - self.energy_out_J

    def account(self, work_out_J: float, dissipated_J: float = 0.0) -> None:
        """One sample's energy: ``work_out_J`` left the channel here (< 0: it entered here).

        Energy that enters while W < 0 first pays the debt (it came back through the port that let
        it out too early; sending it on as well would count it twice), the rest is sent on."""
        if work_out_J > 0.0:
            self.energy_out_J += work_out_J
        else:
            entered = -work_out_J
            debt = self.energy_out_J - self.remote_in_J - self.repaid_J
            if debt > 0.0:
                repay = entered if entered < debt else debt
                self.repaid_J += repay
                entered -= repay
            self.energy_in_J += entered
        self.dissipated_J += dissipated_J


def damping_force(force_N, velocity_m_s, dt_s: float, allowed_J: float,
                  mobility=(0.0, 0.0, 0.0)) -> tuple[float, float, float]:
    """The series controller (P4): ``(fx, fy, alpha)`` of the damping force ``-alpha v`` that keeps
    the work of the port's force this sample, ``(f - alpha v).v' dt``, within ``allowed_J`` (the
    observer's W; when W < 0 the debt is paid back too).

    ``velocity_m_s`` is the port's velocity over the sample without the controller. A device that
    integrates its force (the master's admittance) answers the controller's own force ``u`` within
    the same sample, ``v' = v + G u``: ``mobility`` is ``G`` as ``(gxx, gxy, gyy)`` (zeros: a velocity
    the force does not change), and ``alpha`` is the root of the quadratic
    ``(f - a d).(v - a G d) dt = allowed`` (``d = v/|v|``, ``a = alpha |v|``), so the observer's
    value after the sample is what the controller aimed at, not one sample late.

    ``alpha = 0`` when ``f`` lets out no more than allowed, or the port is at rest. The damping force
    is at most ``min(|f|, 2 f.d)``: ``|f - alpha v| <= |f|``, the controller never pushes harder
    than the force it corrects."""
    vx, vy = velocity_m_s
    fx, fy = force_N
    power_W = fx * vx + fy * vy
    v2 = vx * vx + vy * vy
    if power_W * dt_s <= allowed_J or power_W <= 0.0 or v2 == 0.0:
        return 0.0, 0.0, 0.0
    speed = math.sqrt(v2)
    dx, dy = vx / speed, vy / speed
    gxx, gxy, gyy = mobility
    gdx, gdy = gxx * dx + gxy * dy, gxy * dx + gyy * dy
    c2 = dx * gdx + dy * gdy  # d.G.d >= 0
    c1 = fx * gdx + fy * gdy + speed
    c0 = power_W - allowed_J / dt_s  # > 0
    limit = min(math.hypot(fx, fy), 2.0 * power_W / speed)
    if c1 <= 0.0:
        push = limit
    elif c2 * c0 < 1e-12 * c1 * c1:  # G ~ 0 along d: the linear case, Hannaford & Ryu's alpha
        push = c0 / c1
    else:
        disc = c1 * c1 - 4.0 * c2 * c0
        push = (c1 - math.sqrt(disc)) / (2.0 * c2) if disc >= 0.0 else c1 / (2.0 * c2)
    if push > limit:
        push = limit
    alpha = push / speed
    return -alpha * vx, -alpha * vy, alpha


def limit_displacement(displacement_m, force_N, allowed_J: float, hold_N: float = 0.0,
                       release_m: float = math.inf, stiffness_N_m: float | None = None) -> tuple[float, float, float]:
    """The parallel controller (P5): ``(dx, dy, withheld_J)``, the displacement whose work against
    the environment is at most ``allowed_J`` (the observer's W), and the work it kept back.

    The work is bounded before the step with the force of the step before, ``f_e``, by (P5): along
    ``f_e`` the displacement's part ``a`` (> 0: backing off) does ``-|f_e| a``; across ``f_e`` the force
    may turn against the motion within the step (friction, whose direction follows the sliding), so
    the part ``p`` across it is charged at ``|f_e| |p|``, the most it can cost; given the contact's
    ``stiffness_N_m`` ``k``, the force's rise within a step into it, ``k a^2 / 2``, is charged too, and
    a back-off gains only what the falling force gives. When the bound exceeds ``allowed_J``, the
    backing off is kept and the motion into and across ``f_e`` is scaled down to what ``allowed_J``
    pays for.

    With W < 0 (a touch stored more energy in the contact than the master had put in) the target
    backs off along ``f_e``, at most ``release_m`` per step beyond the command, while the force is
    above ``hold_N``, and (given ``stiffness_N_m``) by no more than takes a contact that stiff down
    to ``hold_N``: the touch's excess is taken back gently, and the contact is kept (a target that
    lets go walks straight back into the obstacle once the force is gone: a tapping cycle). What
    the contact gives back pays the port's debt (``ChannelPort.account``). ``withheld_J = 0``:
    nothing withheld."""
    dx, dy = displacement_m
    fx, fy = force_N
    norm = math.hypot(fx, fy)
    if norm == 0.0:
        return dx, dy, 0.0
    if allowed_J < 0.0 and norm <= hold_N:
        allowed_J = 0.0
    ux, uy = fx / norm, fy / norm
    along = dx * ux + dy * uy
    px, py = dx - along * ux, dy - along * uy  # across f_e
    back = along if along > 0.0 else 0.0
    into = back - along  # >= 0: the part into f_e
    k = stiffness_N_m or 0.0
    linear = norm * (into + math.hypot(px, py))  # into f_e and across it, at the most it costs
    rise = 0.5 * k * into * into  # the force's rise within the step, into a contact of stiffness k

    def gain(b):  # what backing off by b gains: the force falls within the step, to 0 at most
        return norm * b - 0.5 * k * b * b if k * b < norm else 0.5 * norm * norm / k

    gain_J = gain(back)
    bound_J = linear + rise - gain_J  # (P5)
    if bound_J <= allowed_J:
        return dx, dy, 0.0
    budget = allowed_J + gain_J
    if budget > 0.0:  # keep the backing off, scale the rest down by s: rise s^2 + linear s = budget
        s = 2.0 * budget / (linear + math.sqrt(linear * linear + 4.0 * rise * budget))
        nx, ny = back * ux + s * (px - into * ux), back * uy + s * (py - into * uy)
        return nx, ny, bound_J - allowed_J
    # a debt: no motion into or across f_e; back off to pay it, at most release_m per step
    want = -allowed_J / norm
    if stiffness_N_m is not None:
        want = min(want, (norm - hold_N) / stiffness_N_m)
    back_to = max(back, min(want, release_m))
    return back_to * ux, back_to * uy, bound_J + gain(back_to)


def touch_step_m(allowed_J: float, touch_energy_J: float, stiffness_N_m: float) -> float:
    """The longest step out of contact whose touch, were an obstacle of ``stiffness_N_m`` just
    ahead, stores at most ``allowed_J + touch_energy_J`` (P7): ``d = sqrt(2 (W + E_t) / k)``, 0 when
    the port's debt already takes ``touch_energy_J``."""
    budget_J = allowed_J + touch_energy_J
    return math.sqrt(2.0 * budget_J / stiffness_N_m) if budget_J > 0.0 else 0.0


class FixturePort:
    """The guidance fixture as a one-port (P6): observer, controller and the stiffness changes."""

    __slots__ = ("absorbed_J", "dissipated_J", "stiffness_injected_J", "_k")

    def __init__(self):
        self.absorbed_J = 0.0  # V(0) + sum -f_a.dx: the master starts on the path, V(0) = 0 unless told
        self.dissipated_J = 0.0
        self.stiffness_injected_J = 0.0
        self._k = None

    @property
    def observed_J(self) -> float:
        return self.absorbed_J + self.dissipated_J

    def start(self, stiffness_N_m: float, perpendicular_error_m: float) -> None:
        """The fixture's initial store V(0) = k x^2 / 2 (the master may start off the path)."""
        self._k = stiffness_N_m
        self.absorbed_J = 0.5 * stiffness_N_m * perpendicular_error_m * perpendicular_error_m

    def stiffness(self, stiffness_N_m: float, perpendicular_error_m: float) -> None:
        """Note this tick's stiffness: a change while stretched injects (k' - k) x^2 / 2."""
        k = self._k
        if k is None:
            self.start(stiffness_N_m, perpendicular_error_m)
            return
        if stiffness_N_m != k:
            self.stiffness_injected_J += 0.5 * (stiffness_N_m - k) * perpendicular_error_m * perpendicular_error_m
            self._k = stiffness_N_m

    def account(self, fixture_work_out_J: float, dissipated_J: float) -> None:
        """One tick: the fixture did ``fixture_work_out_J`` on the master; the controller took out
        ``dissipated_J``."""
        self.absorbed_J -= fixture_work_out_J
        self.dissipated_J += dissipated_J
