"""``ddteleop study``: the paper's experiment (Secs. 5.3-5.4, 6), emulated.

Every emulated subject runs every condition once, in an order drawn per subject from the study
seed (Sec. 5.4: random order to reduce learning effects). Trials run on the in-memory bus (virtual
clock, seeded, faster than real time) on the Dask runner (``ddteleop/runner.py``: ``--jobs`` local
worker processes, or the cluster at ``--scheduler``), or with ``--distributed`` one after the other
through the real Zenoh services (``ddteleop launch``) in real time. Writes trials.csv, stats.json
and report.md (with its figures) into ``--out``.
"""

from __future__ import annotations

import gc
import json
import math
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from services.common.conditions import CONDITIONS
from services.common.config import ConfigError

from . import calibration
from .config_args import add_config_args, config_from_args, forwarded_config_argv

# The study records through the conductor only (no recorder): slave/links is display only, so the
# arm's link poses are not published (the same trial otherwise, bit for bit). A --set flag overrides.
STUDY_OVERRIDES = ("slave.links_rate_hz=0",)
ROW_MEASURES = ("rms_on_path_m", "rms_off_path_m", "internal_force_on_N", "internal_force_off_N", "pd_diff",
                "pd_diff_on", "pd_diff_off", "pd12_on", "pd12_off", "map_effort_W", "samples_on", "samples_off")


def add_study_args(p) -> None:

    add_config_args(p)
    p.add_argument("--subjects", type=int, default=12, help="number of emulated subjects (default 12, Sec. 5.4)")
    p.add_argument("--conditions", default=",".join(CONDITIONS), help="comma-separated conditions (default all five)")
    add_runner_args(p)
    p.add_argument("--distributed", action="store_true", help="run each trial through the Zenoh services in real time")
    p.add_argument("--no-responses", action="store_true", help="skip the Fig. 5 response trials")
    p.add_argument("--out", required=True, metavar="DIR")


def add_runner_args(p) -> None:
    from .runner import local_cores

    p.add_argument("--jobs", type=int, default=local_cores(),
                   help="local worker processes (default: the cores this process may run on)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:PORT) instead of "
                        "local worker processes (docs/sweep.md)")


def condition_order(seed: int, subject: int, conditions) -> list[str]:
    """The subject's seeded random order of the conditions (Sec. 5.4)."""
    rng = np.random.default_rng([seed, subject, 5])
    return [conditions[i] for i in rng.permutation(len(conditions))]


def trial_seed(seed: int, subject: int, condition: str) -> int:
    """A trial's own seed: the same subject and condition give the same trial whatever the order."""
    return int(np.random.default_rng([seed, subject, CONDITIONS.index(condition)]).integers(0, 2**31 - 1))


def _trial_overrides(base_overrides, subject, condition, seed) -> list[str]:
    return list(STUDY_OVERRIDES) + list(base_overrides) + [f'trial.condition="{condition}"', f"trial.subject={subject}",
                                   f"trial.seed={trial_seed(seed, subject, condition)}", f"trial.population_seed={seed}",
                                   f'trial.session="s{subject}{condition}"']


def run_one(config, task, subject, condition, order_index, code=None, trace=False):
    """One in-memory trial of ``config`` on ``task`` (``runner.task_data``) -> (row, pd12 series),
    and its response trace (``response_of``) as a third item if ``trace``.
    Runs on a worker; ``code`` is the client's code version, which the worker's must equal."""
    from .runner import require_code_version, task_from_data
    from .trial import run_memory_trial

    require_code_version(code)
    task = task_from_data(task)
    t0 = time.perf_counter()
    with _without_gc():
        conductor, nodes, bus = run_memory_trial(config, task=task, wire_bytes=False)  # same samples, no msgpack bytes
    wall = time.perf_counter() - t0
    metrics = conductor.metrics()
    out = (_row(metrics, subject, condition, order_index, wall), metrics["measures"].get("pd12_series_10hz", []))
    return (*out, response_of(conductor)) if trace else out


@contextmanager
def _without_gc():
    """The cyclic garbage collector off for one trial: a trial makes no reference cycles
    (``gc.collect()`` after a one-lap trial finds nothing), so the collector would only walk the
    growing record again and again (2 % of a trial's CPU time)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _row(metrics, subject, condition, order_index, wall):
    m = metrics["measures"]
    row = {"subject": subject, "condition": condition, "order": order_index}
    for k in ROW_MEASURES:
        row[k] = m.get(k, math.nan)
    row.update({"duration_s": metrics["duration_s"], "laps": metrics["laps"],
                "mean_stiffness_N_m": metrics["stiffness"]["mean_N_m"], "end_reason": metrics["end_reason"],
                "wall_s": wall})
    return row


def run_one_distributed(args, config_path, overrides, subject, condition, order_index, out: Path):
    trial_dir = out / "trials" / f"s{subject:02d}_{condition}"
    argv = [sys.executable, "-m", "ddteleop.cli", "launch", "--out", str(trial_dir), "--no-recorder"]
    if config_path:
        argv += ["--config", str(config_path)]
    for o in overrides:
        argv += ["--set", o]
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"trial s{subject} {condition} failed:\n{proc.stderr[-2000:]}")
    metrics = json.loads((trial_dir / "metrics.json").read_text())
    return _row(metrics, subject, condition, order_index, time.perf_counter() - t0), metrics["measures"].get("pd12_series_10hz", [])


def response_cases(base_overrides, seed: int) -> dict:
    """Fig. 5-style responses of subject 0: its study trial of each reward structure, and its nP
    trial again at a large and a small μ; name -> config overrides. The first three are the study's
    own trials (``_trial_overrides``), so the figures show trials the statistics are computed on, and
    the study's runner takes their traces from those trials instead of running them twice."""
    from services.assist.dd import MU_LARGE, MU_SMALL

    def of(condition, *extra):
        return _trial_overrides(base_overrides, 0, condition, seed) + list(extra)

    return {
        "nP": of("nP"),
        "Tk": of("Tk"),
        "In": of("In"),
        # Fig. 5a/b's caption: k_T = -1 (the study's nP prints +1, services/assist/dd.py)
        f"nP, k_T = -1, large mu ({MU_LARGE:g})": of("nP", "dd.k_T=-1.0", f"dd.mu={MU_LARGE}"),
        f"nP, k_T = -1, small mu ({MU_SMALL:g})": of("nP", "dd.k_T=-1.0", f"dd.mu={MU_SMALL}"),
    }


def response_trace(config, task=None, code=None) -> dict:
    """One response trial -> its trace for the report. Runs on a worker (``task``: ``runner.task_data``)."""
    from .runner import require_code_version, task_from_data
    from .trial import run_memory_trial

    require_code_version(code)
    with _without_gc():
        conductor, _, _ = run_memory_trial(config, task=task_from_data(task) if task else None, wire_bytes=False)
    return response_of(conductor)


def response_of(conductor) -> dict:
    """A finished trial's trace for the report's Fig. 5-style plot."""
    a = conductor.assist_arrays()
    m = conductor.arrays()
    return {
        "t_s": a["t_s"].tolist(),
        "stiffness_N_m": a["stiffness_N_m"].tolist(),
        "p_interaction": a["p_interaction"].tolist(),
        "delta_w": a["delta_w"].tolist(),
        "off_path_windows": off_path_windows(m["t_s"], m["on_path"]),
    }


def response_traces(config_path, base_overrides, seed: int) -> dict:
    """All of ``response_cases``, one after the other in this process."""
    from .config import load_config

    return {name: response_trace(load_config(config_path, ov)) for name, ov in response_cases(base_overrides, seed).items()}


def off_path_windows(t_s, on_path) -> list[tuple[float, float]]:
    t = np.asarray(t_s)
    off = ~np.asarray(on_path, dtype=bool)
    windows, start = [], None
    for i, o in enumerate(off):
        if o and start is None:
            start = t[i]
        elif not o and start is not None:
            windows.append((float(start), float(t[i])))
            start = None
    if start is not None:
        windows.append((float(start), float(t[-1])))
    return windows


def trial_plan(base_overrides, seed: int, subjects: int, conditions=CONDITIONS) -> list[tuple]:
    """Each trial of a study as ``(subject, condition, order, overrides)``, every subject's
    conditions in its seeded order."""
    return [(subject, condition, idx, _trial_overrides(base_overrides, subject, condition, seed))
            for subject in range(subjects)
            for idx, condition in enumerate(condition_order(seed, subject, conditions))]


def study_plan(args, seed: int, conditions) -> tuple[list[str], list[tuple]]:
    """The command's ``--set`` overrides, and each trial as ``(subject, condition, order, overrides)``."""

    fwd = forwarded_config_argv(args)
    base_overrides = [fwd[i + 1] for i in range(len(fwd)) if fwd[i] == "--set"]
    return base_overrides, trial_plan(base_overrides, seed, args.subjects, conditions)


def main(args) -> int:
    from .report import write_report, write_trials_csv

    conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
    for c in conditions:
        if c not in CONDITIONS:
            raise ConfigError("--conditions", f"unknown condition {c!r} (known: {', '.join(CONDITIONS)})")
    if args.subjects < 1:
        raise ConfigError("--subjects", "must be >= 1")
    if args.jobs < 1:
        raise ConfigError("--jobs", "must be >= 1")
    base = config_from_args(args)  # validates every flag once, before any trial starts
    seed = base.trial.seed
    config_path = args.config
    base_overrides, plan = study_plan(args, seed, conditions)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    responses = {} if args.no_responses else response_cases(base_overrides, seed)
    traces = {}
    rows, series = [], {}
    t0 = time.perf_counter()
    if args.distributed:
        from tqdm import tqdm

        bar = tqdm(total=len(plan), desc="trials", unit="trial", file=sys.stderr, disable=None)
        for subject, condition, idx, ov in plan:
            row, pd12 = run_one_distributed(args, config_path, ov, subject, condition, idx, out)
            rows.append(row)
            series.setdefault(subject, {})[condition] = pd12
            bar.update()
        bar.close()
        wall, jobs = time.perf_counter() - t0, 1
    else:
        rows, series, traces, wall, jobs = _run_on_dask(args, base.task(), config_path, plan, responses, t0)
    rows.sort(key=lambda r: (r["subject"], CONDITIONS.index(r["condition"])))
    simulated = sum(r["duration_s"] for r in rows)

    write_trials_csv(out / "trials.csv", rows)
    stats = study_stats(rows, series, {"trials": len(rows), "wall_s": wall, "simulated_s": simulated,
                    "real_time_factor": simulated / wall if wall > 0 else math.nan,
                    "jobs": jobs, "bus": "zenoh" if args.distributed else "memory",
                    "seed": seed, "subjects": args.subjects, "conditions": conditions,
                    "config": base.as_dict(), "study_overrides": list(STUDY_OVERRIDES)})
    stats["calibration"] = calibration.score(stats, min(ob.radius_m for ob in base.task().obstacles))
    write_stats(out / "stats.json", stats)
    if args.distributed and responses:
        traces = response_traces(config_path, base_overrides, seed)
    write_report(out, rows, stats, traces)
    print(f"{len(rows)} trials, {simulated:.0f} s simulated in {wall:.0f} s wall "
          f"(x{simulated / wall:.1f} real time); study done in {time.perf_counter() - t0:.0f} s; "
          f"wrote {out / 'trials.csv'}, {out / 'stats.json'}, {out / 'report.md'}")
    return 0


def study_stats(rows, series, run: dict) -> dict:
    """``stats.json``: every test of ``stats.run_all`` and, under ``run``, how the trials were run."""
    from .stats import run_all

    stats = run_all(rows, series)
    stats["run"] = run
    return stats


def study_in_process(seed: int, subjects: int, laps: float, extra_overrides=(), ranges=None) -> dict:
    """Every trial of a study run one after another in this process, the subjects drawn from
    ``ranges`` (``subjects.population``; None: the defaults), and its statistics with their
    calibration score: one point and seed of ``bench/calibrate.py``, which runs several of them
    as Dask tasks (``--jobs``). The trials are the study's own (its overrides, seeds, orders)."""
    from contextlib import nullcontext

    from services.operator.subjects import population

    from . import calibration
    from .config import load_config
    from .runner import task_data

    rows, series = [], {}
    task = data = None
    with population(ranges) if ranges else nullcontext():
        for subject, condition, idx, overrides in trial_plan([f"trial.laps={laps}", *extra_overrides], seed, subjects):
            config = load_config(None, overrides)
            if task is None:
                task = config.task()
                data = task_data(task)
            row, pd12 = run_one(config, data, subject, condition, idx)
            rows.append(row)
            series.setdefault(subject, {})[condition] = pd12
    stats = study_stats(rows, series, {"seed": seed, "subjects": subjects})
    stats["calibration"] = calibration.score(stats, min(ob.radius_m for ob in task.obstacles))
    return stats


def write_stats(path: Path, stats: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(stats, indent=2, default=_json_default) + "\n")


def _run_on_dask(args, task, config_path, plan, responses, t0):
    """The study's trials, then (queued behind them, so they fill the cores while the last trials
    finish) the response trials that are not study trials, on the runner. A failed trial does not stop the others; the study
    then stops with every failure named, as its statistics need every trial."""
    from .config import load_config
    from .runner import Job, code_version, dask_client, run_jobs, task_data, worker_count

    task = task_data(task)
    code = code_version()
    # a response case that is one of the study's trials comes back with that trial
    traced = {tuple(ov): name for name, ov in responses.items()}
    jobs = []
    for subject, condition, idx, ov in plan:
        name = traced.pop(tuple(ov), None)
        jobs.append(Job(f"s{subject} {condition}", run_one, (load_config(config_path, ov), task, subject, condition, idx,
                                                             code, name is not None), meta=("trial", name)))
    jobs += [Job(f"response {name}", response_trace, (load_config(config_path, list(ov)), task, code), priority=-1,
                 meta=("response", name)) for ov, name in traced.items()]
    rows, series, traces, failed = [], {}, {}, []
    wall = math.nan
    left = len(plan)
    with dask_client(args.scheduler, args.jobs) as client:
        n_workers = worker_count(client)
        for outcome in run_jobs(client, jobs):
            kind, name = outcome.job.meta
            if not outcome.ok:
                failed.append(f"{outcome.job.name}: {outcome.error.strip().splitlines()[-1]}")
            elif kind == "response":
                traces[name] = outcome.value
            else:
                row, pd12, *trace = outcome.value
                rows.append(row)
                series.setdefault(row["subject"], {})[row["condition"]] = pd12
                if name is not None:
                    traces[name] = trace[0]
            if kind == "trial":
                left -= 1
                if left == 0:
                    wall = time.perf_counter() - t0
    traces = {name: traces[name] for name in responses if name in traces}  # the report's order, not completion's
    if failed:
        raise RuntimeError(f"{len(failed)} of {len(jobs)} trials failed (each tried twice):\n  " + "\n  ".join(failed))
    return rows, series, traces, wall, n_workers


def _json_default(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(type(v))
