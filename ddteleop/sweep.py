"""``ddteleop sweep``: the study's design over a grid of parameters, on the Dask runner, resumable.

Every grid point is a study (``--subjects`` x ``--conditions``, orders and seeds as ``ddteleop
study`` draws them) with the point's values as ``--set`` overrides after the command's own. An axis
is ``section.field=V1,V2,...`` (values parsed as ``--set`` parses them), or a named preset set
(``reward=nP,Tk,In``: the DD reward structure, ``dd.preset``, for every condition). Axes are
crossed, or paired with ``--zip``.

Each trial is keyed by ``runner.trial_key`` (its whole configuration, the task, the code version).
Its outcome is appended to ``DIR/journal.jsonl`` the moment it arrives; running the same command
again runs only the trials without a finished line there, so an interrupted sweep resumes with
every trial exactly once. From the journal: ``trials.parquet`` and its twin ``trials.csv`` (one row
per trial, the swept parameters as columns), ``points/NNN/stats.json`` for every grid point whose
subject x condition block is complete, and ``report.md`` with its figures (``sweep_report.py``).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass
from itertools import product
from pathlib import Path

from services.common.conditions import CONDITIONS
from services.common.config import ConfigError, parse_override

from .config_args import add_config_args, config_from_args, forwarded_config_argv
from .study import ROW_MEASURES, STUDY_OVERRIDES, _trial_overrides, condition_order, run_one

# named preset sets: axis name -> the config key its values set
PRESET_AXES = {"reward": "dd.preset"}
# set per trial by the runner: sweeping them would break the study's design
PER_TRIAL_KEYS = ("trial.condition", "trial.subject", "trial.seed", "trial.population_seed", "trial.session")
JOURNAL = "journal.jsonl"
ROW_TAIL = ("duration_s", "laps", "mean_stiffness_N_m", "end_reason")


@dataclass(frozen=True)
class Axis:
    name: str  # as given on the command line, the table's column: "dd.mu", "reward"
    key: str  # the config key it sets: "dd.mu", "dd.preset"
    texts: tuple  # each value as written, for the override
    values: tuple  # each value parsed


def parse_axis(text: str) -> Axis:
    """``'dd.mu=2,5,20'`` -> Axis; a clear ConfigError for a malformed or forbidden axis."""
    if "=" not in text:
        raise ConfigError(f"--grid {text}", "an axis must look like section.field=V1,V2,... or reward=nP,Tk,In")
    name, raw = (part.strip() for part in text.split("=", 1))
    key = PRESET_AXES.get(name, name)
    if "." not in key:
        raise ConfigError(f"--grid {name}", f"not a section.field key nor a preset set ({', '.join(PRESET_AXES)})")
    if key in PER_TRIAL_KEYS:
        raise ConfigError(f"--grid {name}", "set per trial by the sweep (use --conditions, --subjects, --seed)")
    texts = tuple(t.strip() for t in raw.split(","))
    if not texts or any(not t for t in texts):
        raise ConfigError(f"--grid {name}", f"empty value in {raw!r}")
    values = tuple(parse_override(f"{key}={t}")[1] for t in texts)
    if len(set(map(repr, values))) != len(values):
        raise ConfigError(f"--grid {name}", f"a value appears twice in {raw!r}")
    return Axis(name, key, texts, values)


def grid_points(axes: list[Axis], zipped: bool = False) -> list[tuple[int, ...]]:
    """Each grid point as one value index per axis: the axes crossed, or paired (``zipped``)."""
    if zipped:
        lengths = {len(a.values) for a in axes}
        if len(lengths) > 1:
            raise ConfigError("--zip", "paired axes need the same number of values, got "
                              + ", ".join(f"{a.name}: {len(a.values)}" for a in axes))
        return [(i,) * len(axes) for i in range(lengths.pop())]
    return list(product(*(range(len(a.values)) for a in axes)))


def point_overrides(axes: list[Axis], point: tuple[int, ...]) -> list[str]:
    return [f"{a.key}={a.texts[i]}" for a, i in zip(axes, point)]


def point_label(axes: list[Axis], point: tuple[int, ...]) -> str:
    return ", ".join(f"{a.name}={a.texts[i]}" for a, i in zip(axes, point))


@dataclass
class PlannedTrial:
    point: int  # index into the grid points
    subject: int
    condition: str
    order: int
    config: object
    key: str


def add_sweep_args(p) -> None:
    from .study import add_runner_args

    add_config_args(p)
    p.add_argument("--grid", action="append", default=[], required=True, metavar="AXIS=V1,V2,...",
                   help="a swept parameter: section.field=V1,V2,... (e.g. dd.mu=2,5,20, links.delay_ms=0,100), "
                        f"or a preset set ({', '.join(f'{k}: {v}' for k, v in PRESET_AXES.items())}); repeatable")
    p.add_argument("--zip", action="store_true", help="pair the axes value by value instead of crossing them")
    p.add_argument("--subjects", type=int, default=12, help="emulated subjects per grid point (default 12)")
    p.add_argument("--conditions", default=",".join(CONDITIONS), help="comma-separated conditions (default all five)")
    add_runner_args(p)
    p.add_argument("--no-report", action="store_true", help="write the table only: no per-point statistics, no report")
    p.add_argument("--out", required=True, metavar="DIR", help="results; the same DIR again resumes the sweep")


def parse_conditions(text: str) -> list[str]:
    conditions = [c.strip() for c in text.split(",") if c.strip()]
    for c in conditions:
        if c not in CONDITIONS:
            raise ConfigError("--conditions", f"unknown condition {c!r} (known: {', '.join(CONDITIONS)})")
    if not conditions or len(set(conditions)) != len(conditions):
        raise ConfigError("--conditions", f"need distinct conditions, got {text!r}")
    return conditions


def plan_sweep(args, axes, points, task) -> list[PlannedTrial]:
    """Every trial of the sweep with its whole configuration (each validated here, on the client)."""
    from .config import load_config
    from .runner import trial_key

    base = config_from_args(args)
    fwd = forwarded_config_argv(args)
    base_overrides = [fwd[i + 1] for i in range(len(fwd)) if fwd[i] == "--set"]
    seed = base.trial.seed
    conditions = parse_conditions(args.conditions)
    plan = []
    for p, point in enumerate(points):
        grid = base_overrides + point_overrides(axes, point)
        try:
            load_config(args.config, grid)
        except ConfigError as exc:
            raise ConfigError(f"grid point {point_label(axes, point)}: {exc.parameter}", str(exc).split(": ", 1)[-1]) from None
        for subject in range(args.subjects):
            for order, condition in enumerate(condition_order(seed, subject, conditions)):
                config = load_config(args.config, _trial_overrides(grid, subject, condition, seed))
                plan.append(PlannedTrial(p, subject, condition, order, config, trial_key(config, task)))
    return plan


# ---------------------------------------------------------------------- the journal
def read_journal(path: Path) -> dict:
    """key -> its last line in the journal. A line cut short by a crash (the last) is skipped."""
    done = {}
    if not path.exists():
        return done
    with path.open() as fh:
        for line in fh:
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(entry, dict) and "key" in entry:
                done[entry["key"]] = entry
    return done


class Journal:
    """Append-only: one JSON line per finished trial, flushed to disk before the next is taken."""

    def __init__(self, path: Path):
        self.path = path
        self._fh = path.open("a")
        # a line cut short by a crash gets its newline: else the next line would be appended to it,
        # and both lost to read_journal
        if self._fh.tell() and not _ends_with_newline(path):
            self._fh.write("\n")

    def write(self, entry: dict) -> None:
        self._fh.write(json.dumps(entry, allow_nan=True) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def _ends_with_newline(path: Path) -> bool:
    with path.open("rb") as fh:
        fh.seek(-1, os.SEEK_END)
        return fh.read(1) == b"\n"


def _entry(outcome, code: str) -> dict:
    trial: PlannedTrial = outcome.job.meta
    entry = {"key": trial.key, "status": "ok" if outcome.ok else "failed", "attempts": outcome.attempts,
             "code": code, "point": trial.point, "subject": trial.subject, "condition": trial.condition,
             "errors": outcome.errors}
    if outcome.ok:
        row, pd12 = outcome.value
        entry.update(row=row, pd12=list(pd12))
    else:
        entry["error"] = outcome.error
    return entry


# ---------------------------------------------------------------------- results
def table_rows(axes, points, plan, journal: dict) -> list[dict]:
    """One row per planned trial that has a journal line, in the plan's order."""
    rows = []
    for t in plan:
        entry = journal.get(t.key)
        if entry is None:
            continue
        row = {"point": t.point}
        row.update({a.name: a.values[i] for a, i in zip(axes, points[t.point])})
        row.update({"subject": t.subject, "condition": t.condition, "order": t.order})
        got = entry.get("row") or {}
        for k in ROW_MEASURES + ROW_TAIL:
            row[k] = got.get(k, "" if k == "end_reason" else math.nan)
        row["status"] = entry["status"]
        row["error"] = (entry.get("error") or "").strip().splitlines()[-1:][0] if entry.get("error") else ""
        row["key"] = t.key
        rows.append(row)
    return rows


def write_table(out: Path, rows: list[dict]) -> None:
    """``trials.parquet`` and ``trials.csv`` (floats at full precision, NaN as an empty cell)."""
    import pandas as pd

    df = pd.DataFrame(rows)
    df.to_parquet(out / "trials.parquet", index=False)
    df.to_csv(out / "trials.csv", index=False)


def point_stats(args, axes, points, plan, journal, conditions) -> dict:
    """``points/NNN/stats.json`` (as ``ddteleop study`` writes it) for each grid point whose every
    subject x condition trial finished; point index -> its stats."""
    from .study import study_stats, write_stats

    out = Path(args.out)
    by_point: dict[int, list[PlannedTrial]] = {}
    for t in plan:
        by_point.setdefault(t.point, []).append(t)
    result = {}
    for p, trials in sorted(by_point.items()):
        entries = [journal.get(t.key) for t in trials]
        if not all(e is not None and e["status"] == "ok" for e in entries):
            continue
        rows = [dict(e["row"], subject=t.subject, condition=t.condition, order=t.order) for t, e in zip(trials, entries)]
        rows.sort(key=lambda r: (r["subject"], CONDITIONS.index(r["condition"])))
        series: dict = {}
        for t, e in zip(trials, entries):
            series.setdefault(t.subject, {})[t.condition] = e["pd12"]
        simulated = sum(r["duration_s"] for r in rows)
        stats = study_stats(rows, series, {
            "trials": len(rows), "simulated_s": simulated, "trial_wall_s": sum(r["wall_s"] for r in rows),
            "seed": trials[0].config.trial.population_seed, "subjects": args.subjects, "conditions": conditions,
            "point": {a.name: a.values[i] for a, i in zip(axes, points[p])}, "study_overrides": list(STUDY_OVERRIDES)})
        write_stats(out / "points" / f"{p:03d}" / "stats.json", stats)
        result[p] = stats
    return result


def main(args, trial_fn=run_one) -> int:
    """``trial_fn(config, task, subject, condition, order, code) -> (row, pd12)`` runs one trial on a
    worker (the study's ``run_one``)."""
    from .runner import Job, code_version, dask_client, run_jobs, task_data
    from .sweep_report import write_sweep_report

    if args.subjects < 1:
        raise ConfigError("--subjects", "must be >= 1")
    if args.jobs < 1:
        raise ConfigError("--jobs", "must be >= 1")
    axes = [parse_axis(g) for g in args.grid]
    names = [a.key for a in axes]
    if len(set(names)) != len(names):
        raise ConfigError("--grid", f"the same parameter swept twice: {', '.join(names)}")
    points = grid_points(axes, args.zip)
    conditions = parse_conditions(args.conditions)

    task = task_data(config_from_args(args).task())  # read once, here; workers get it as data
    plan = plan_sweep(args, axes, points, task)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    journal = read_journal(out / JOURNAL)
    code = code_version()
    todo, seen = [], set()
    for t in plan:
        entry = journal.get(t.key)
        if (entry is None or entry["status"] != "ok") and t.key not in seen:
            seen.add(t.key)
            todo.append(t)
    print(f"sweep: {len(plan)} trials ({len(points)} grid points x {args.subjects} subjects x {len(conditions)} "
          f"conditions); {len(plan) - len(todo)} already in {out / JOURNAL}, {len(todo)} to run", file=sys.stderr)
    t0 = time.perf_counter()
    interrupted = False
    if todo:
        jobs = [Job(f"{point_label(axes, points[t.point])} s{t.subject} {t.condition}", trial_fn,
                    (t.config, task, t.subject, t.condition, t.order, code), meta=t) for t in todo]
        writer = Journal(out / JOURNAL)
        try:
            with dask_client(args.scheduler, args.jobs, dashboard=True) as client:
                if "dashboard" in client.scheduler_info().get("services", {}):
                    print(f"sweep: Dask dashboard at {client.dashboard_link}", file=sys.stderr)
                for outcome in run_jobs(client, jobs):
                    entry = _entry(outcome, code)
                    writer.write(entry)
                    journal[entry["key"]] = entry
        except KeyboardInterrupt:
            interrupted = True
        finally:
            writer.close()
    wall = time.perf_counter() - t0
    rows = table_rows(axes, points, plan, journal)
    write_table(out, rows)
    failed = [r for r in rows if r["status"] != "ok"]
    if interrupted:
        print(f"sweep: interrupted; {len(rows)} of {len(plan)} trials in {out / 'trials.parquet'}; "
              "run the same command again to finish", file=sys.stderr)
        return 130
    if args.no_report:
        print(f"sweep: {len(rows) - len(failed)} trials ok, {len(failed)} failed; ran {len(todo)} in {wall:.0f} s; "
              f"wrote {out / 'trials.parquet'}, {out / 'trials.csv'}")
        return 1 if failed else 0
    stats = point_stats(args, axes, points, plan, journal, conditions)
    write_sweep_report(out, axes, points, rows, stats, conditions, {
        "command": "ddteleop " + " ".join(sys.argv[1:]) if "sweep" in sys.argv[1:] else "ddteleop sweep",
        "code": code, "trials": len(plan), "ran": len(todo), "wall_s": wall, "zip": args.zip})
    print(f"sweep: {len(rows) - len(failed)} trials ok, {len(failed)} failed; ran {len(todo)} in {wall:.0f} s; "
          f"wrote {out / 'trials.parquet'}, {out / 'trials.csv'}, {len(stats)} points/*/stats.json, {out / 'report.md'}")
    return 1 if failed else 0
