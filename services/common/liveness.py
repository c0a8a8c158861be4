"""Liveness, not just presence: a service whose loop stops beating is hung, though its token stays.

A Zenoh liveliness token lives in Zenoh's own threads: a service whose Python loop hangs keeps it,
and one stopped by SIGSTOP keeps it for Zenoh's 10 s lease. So each service's loop publishes
``<service>/heartbeat`` every ``1 / heartbeat_hz`` s (``services/common/node.py``), and the
conductor runs a ``LivenessWatch`` on the arrivals: a service not heard for ``silence_s`` is hung.

Silence is counted only over the stretches when the watcher could have heard the service. A whole
host that stalls (every process frozen together, the watcher too) silences everyone at once, and
when it resumes the beats come back in some order: counting the stall itself would call whoever
beats last hung. So each check adds to a service's silence at most ``MAX_STEP`` check periods,
and only if some other watched service was heard since the previous check (the medium carried
beats, so this one's absence is its own). When nobody at all is heard while the watcher's own
checks run on time, the medium is what is silent: ``check`` reports that as ``ALL``, which the
conductor names a router fault (in client mode every sample goes through the router).

A process can also be silent because it gets no CPU: on a saturated host the scheduler may leave a
normal-priority service waiting behind the real-time loops for longer than ``silence_s``. Each
heartbeat carries its sender's pid and ``local_host_key()``; where the watcher shares the machine
and PID namespace, it samples the silent process's threads once the silence is half way to a hang
and asks how much of it one of them spent runnable but waiting for a CPU
(``/proc/<pid>/task/*/schedstat``, ``RunQueueWait``); ``STARVED_SHARE`` or more is starvation,
excused up to ``starved_max_s``. A stopped process (SIGSTOP) is not runnable and a deadlocked one
sleeps: neither waits for a CPU.

The watch is pure: arrival times and check times come from the caller, on any clock.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from .config import ConfigError, require_positive

ALL = "*"  # check()'s name for "every watched service at once"
ROUTER = "router"  # the trial's Zenoh router: watched by its answers to the conductor's probe, not by a beat
STARVED_SHARE = 0.25  # of a silence spent runnable but waiting for a CPU: the scheduler's doing, not a hang
MAX_STEP = 2  # check periods one check may add to a silence (a late check does not count its lateness)


@dataclass(frozen=True)
class LivenessConfig:
    """``[liveness]``: how often every service beats, and how long a silence makes it hung."""

    heartbeat_hz: float = 20.0  # 50 ms: ten beats fit in the silence that makes a service hung
    silence_s: float = 0.5  # a service not heard for this long is hung
    # The recorder closes no loop and runs at normal priority beside three real-time ones: on a busy
    # host it falls seconds behind by design and its beats come late (376 ms seen at load 5 on 2
    # cores); its hang costs the recording, not the robot, so it is given longer.
    recorder_silence_s: float = 2.0
    # The router's answers to the conductor's probe (peer mode: it carries no sample of the trial's
    # own services once they have met, so its stop harms no tick). A stranger's 10 kHz flood kept a
    # router from answering for 0.5 s while the trial ran on, so it is given twice that; in client
    # mode a stopped router silences everyone, which is named after silence_s.
    router_silence_s: float = 1.0
    check_hz: float = 20.0  # how often the conductor looks
    # a silent process whose loop spent at least STARVED_SHARE of the silence waiting for a CPU is
    # starved, not hung (a saturated host: three real-time loops on 2 cores); excused this long at most
    starved_max_s: float = 5.0

    def __post_init__(self):
        require_positive("heartbeat_hz", self.heartbeat_hz)
        require_positive("silence_s", self.silence_s)
        require_positive("check_hz", self.check_hz)
        # a silence must span several beats and checks, or one late beat is a hang
        if self.silence_s < 3.0 / self.heartbeat_hz:
            raise ConfigError("silence_s", f"must be >= 3 heartbeat periods ({3.0 / self.heartbeat_hz:g} s)")
        if self.silence_s < 3.0 / self.check_hz:
            raise ConfigError("silence_s", f"must be >= 3 check periods ({3.0 / self.check_hz:g} s)")
        if self.recorder_silence_s < self.silence_s:
            raise ConfigError("recorder_silence_s", f"must be >= silence_s ({self.silence_s:g} s)")
        require_positive("router_silence_s", self.router_silence_s)
        if self.starved_max_s < max(self.recorder_silence_s, self.router_silence_s):
            raise ConfigError("starved_max_s", "must be >= recorder_silence_s and router_silence_s")

    def silence_s_of(self, service: str) -> float:
        if service == ROUTER:  # never shorter than every other service's
            return max(self.router_silence_s, self.silence_s)
        return self.recorder_silence_s if service == "recorder" else self.silence_s

    @property
    def heartbeat_period_s(self) -> float:
        return 1.0 / self.heartbeat_hz

    @property
    def check_period_s(self) -> float:
        return 1.0 / self.check_hz


class LivenessWatch:
    """The silence of each watched service, as the checks saw it (see the module docstring)."""

    def __init__(self, silence_s: float, check_period_s: float, silence_s_of: dict[str, float] | None = None):
        """``silence_s``: the hang threshold, ``silence_s_of`` per service where it differs."""
        require_positive("silence_s", silence_s)
        require_positive("check_period_s", check_period_s)
        self._silence_ns = int(silence_s * 1e9)
        for service, v in (silence_s_of or {}).items():
            require_positive(f"silence_s of {service}", v)
        self._silence_ns_of = {service: int(v * 1e9) for service, v in (silence_s_of or {}).items()}
        self._step_max_ns = int(MAX_STEP * check_period_s * 1e9)
        self.beats: dict[str, int] = {}
        self.silent_ns: dict[str, int] = {}  # service -> silence counted so far
        self.max_silent_ns: dict[str, int] = {}
        self._all_silent_ns = 0
        self.all_silent_max_ns = 0
        self._last_check_ns: int | None = None
        self._heard_since_check: set[str] = set()

    def watch(self, service: str) -> None:
        """Watch ``service`` from now on, even if it never beats (an expected service)."""
        self.beats.setdefault(service, 0)
        self.silent_ns.setdefault(service, 0)
        self.max_silent_ns.setdefault(service, 0)

    def heard(self, service: str) -> None:
        """A beat (or any sample) of ``service`` arrived: its silence starts over."""
        self.watch(service)
        self.beats[service] += 1
        self.silent_ns[service] = 0
        self._heard_since_check.add(service)

    def check(self, now_ns: int) -> list[tuple[str, float]]:
        """``[(service, silent_s)]`` of the services silent for ``silence_s`` or more (``ALL`` for the
        whole medium), longest first."""
        last, self._last_check_ns = self._last_check_ns, now_ns
        heard, self._heard_since_check = self._heard_since_check, set()
        if last is None:
            return []
        step = min(max(0, now_ns - last), self._step_max_ns)
        out = []
        if heard:
            self._all_silent_ns = 0
            for service in self.silent_ns:
                if service not in heard:
                    self.silent_ns[service] += step
                    if self.silent_ns[service] > self.max_silent_ns[service]:
                        self.max_silent_ns[service] = self.silent_ns[service]
                    if self.silent_ns[service] >= self._silence_ns_of.get(service, self._silence_ns):
                        out.append((service, self.silent_ns[service] / 1e9))
        elif self.silent_ns:
            self._all_silent_ns += step
            self.all_silent_max_ns = max(self.all_silent_max_ns, self._all_silent_ns)
            if self._all_silent_ns >= self._silence_ns:
                out.append((ALL, self._all_silent_ns / 1e9))
        return sorted(out, key=lambda x: -x[1])

    def stats(self) -> dict:
        """Per service: beats heard and the longest silence counted (s); the whole medium's too."""
        return {"services": {s: {"beats": self.beats[s], "max_silence_s": round(self.max_silent_ns[s] / 1e9, 3)}
                             for s in sorted(self.silent_ns)},
                "all_silent_max_s": round(self.all_silent_max_ns / 1e9, 3)}


# What ended a trial that failed (``metrics.json`` ``failure.kind``)
FAILURE_KINDS = ("died", "hung", "router", "interrupted", "slow_exit", "unaccounted")


def failure_record(kind: str, message: str, service: str | None = None,
                   detected_after_s: float | None = None) -> dict:
    """``{"kind", "service", "detected_after_s", "message"}``: ``detected_after_s`` from the fault
    (a service's exit, its token's loss, its last beat) to the moment the trial was stopped for it."""
    if kind not in FAILURE_KINDS:
        raise ValueError(f"unknown failure kind {kind!r} (known: {', '.join(FAILURE_KINDS)})")
    after = None if detected_after_s is None else round(max(0.0, float(detected_after_s)), 3)
    return {"kind": kind, "service": service, "detected_after_s": after, "message": message}


class RunQueueWait:
    """How long a process's threads waited for a CPU while runnable, from the kernel's
    ``/proc/<pid>/task/<tid>/schedstat`` (second field, ns), sampled by ``sample``. ``share`` is the
    largest share of a window any one thread spent so: the loop's own thread when the scheduler
    leaves it behind, or the thread it waits on (a Zenoh thread holding the GIL) when that one is
    starved. A stopped or deadlocked process has no thread that waits for a CPU."""

    def __init__(self, keep_s: float = 10.0):
        self.keep_s = keep_s
        self._history: dict[str, list[tuple[float, dict[int, int]]]] = {}

    @staticmethod
    def _read(pid: int) -> dict[int, int] | None:
        out = {}
        try:
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:  # gone
            return None
        for tid in tids:
            try:
                with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
                    out[int(tid)] = int(f.read().split()[1])
            except (OSError, ValueError, IndexError):  # a thread gone meanwhile, or no schedstat
                continue
        return out or None

    def sample(self, name: str, pid: int, now_s: float) -> None:
        waits = self._read(pid)
        if waits is None:
            return
        h = self._history.setdefault(name, [])
        h.append((now_s, waits))
        while h and now_s - h[0][0] > self.keep_s:
            h.pop(0)

    def forget(self, name: str) -> None:
        """Start over (it was heard again: the next silence is a new one)."""
        self._history.pop(name, None)

    def share(self, name: str, window_s: float) -> float | None:
        """The largest share of (up to) the last ``window_s`` one of its threads spent waiting for a
        CPU (None: fewer than two samples)."""
        h = self._history.get(name) or []
        if len(h) < 2:
            return None
        now_s, now_waits = h[-1]
        then_s, then_waits = next(((t, w) for t, w in reversed(h) if now_s - t >= window_s), h[0])
        span = now_s - then_s
        if span <= 0:
            return None
        grown = [now_waits[tid] - then_waits[tid] for tid in now_waits.keys() & then_waits.keys()]
        return max(grown, default=0) / 1e9 / span


def local_host_key() -> str:
    """This machine's boot and PID namespace: two processes with the same key can read each other's
    ``/proc/<pid>`` (a heartbeat carries its sender's; "" where it cannot be known)."""
    try:
        with open("/proc/sys/kernel/random/boot_id") as f:
            boot = f.read().strip()
        return f"{boot}:{os.stat('/proc/self/ns/pid').st_ino}"
    except OSError:
        return ""
