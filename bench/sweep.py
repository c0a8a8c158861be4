"""The Dask runner of ``ddteleop sweep`` / ``study``: throughput, scaling and its overhead per trial.

    .venv/bin/python bench/sweep.py [--trials 8] [--duration 20] [--rounds 4] [--json FILE]

Runs ``--trials`` trials of ``--duration`` simulated seconds (condition nP, subjects 0.., as the
study runs them: ``study.run_one``) three ways, after one warm-up trial per process:

- in this process, one after the other (the baseline: no engine);
- on an embedded LocalCluster of 1 worker, through ``runner.run_jobs``;
- on another of 2 workers.

Both clusters stay up and the three ways take turns, ``--rounds`` times, so a change in the
shared machine's load falls on all three alike; each figure sums its rounds. The defaults (8 trials,
4 rounds: ~4.5 min) because one trial's CPU time spreads by ~5 % between runs: with 4 trials and 2
rounds the overhead figure swung from +0.6 % to +6.3 % on a quiet host.

It prints trials per second with 1 and 2 workers and their ratio (target >= 1.8 on 2 cores), the
engine's overhead per trial against the in-process runner (target <= 5 %), in wall time and in the
worker processes' CPU time (the figure a busy host disturbs least; the scheduler, in this process,
is idle ~1 % of a core), the clusters' start-up, and the projected wall time of the issue's 2,700-trial example (5
delays x 3 mu x 3 reward structures x 12 subjects x 5 conditions, one lap each: the default study's
mean of 29.6 simulated seconds per trial) on 2 cores and on 64 (64 workers as fast as one here, at
the 2-worker run's parallel efficiency). The load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.study import DEFAULT_STUDY_SIMULATED_S  # noqa: E402

EXAMPLE_TRIALS = 5 * 3 * 3 * 12 * 5
MEAN_TRIAL_SIMULATED_S = DEFAULT_STUDY_SIMULATED_S / 60


def _configs(n, duration):
    from ddteleop.config import load_config
    from ddteleop.study import STUDY_OVERRIDES

    return [load_config(overrides=list(STUDY_OVERRIDES) + ["trial.laps=0", f"trial.duration_s={duration}",
                                                          f"trial.subject={i % 12}", f"trial.seed={i}",
                                                          f'trial.session="b{i}"'])
            for i in range(n)]


def in_process(configs, task) -> tuple[float, float, float]:
    """(wall s, CPU s, simulated s) of the trials one after the other in this process (CPU: this
    thread's only, not the clusters' schedulers beside it)."""
    from ddteleop.study import run_one

    t0, c0 = time.perf_counter(), time.thread_time()
    sim = sum(run_one(c, task, i % 12, "nP", 0)[0]["duration_s"] for i, c in enumerate(configs))
    return time.perf_counter() - t0, time.thread_time() - c0, sim


def _cluster_cpu_s(client) -> float:
    """CPU seconds of the cluster's worker processes so far."""
    return sum(client.run(lambda: sum(__import__("os").times()[:2])).values())


def on_cluster(client, configs, task) -> tuple[float, float]:
    """(wall s, CPU s of the workers) of the trials through ``runner.run_jobs``."""
    from ddteleop.runner import Job, code_version, run_jobs
    from ddteleop.study import run_one

    code = code_version()
    jobs = [Job(f"t{i}", run_one, (c, task, i % 12, "nP", 0, code)) for i, c in enumerate(configs)]
    c0, t0 = _cluster_cpu_s(client), time.perf_counter()
    outcomes = list(run_jobs(client, jobs, progress=False))
    wall, cpu = time.perf_counter() - t0, _cluster_cpu_s(client) - c0
    failed = [o.error for o in outcomes if not o.ok]
    if failed:
        raise RuntimeError(failed[0])
    return wall, cpu


def _warm_up(client, config, task):
    from ddteleop.study import run_one

    client.gather([client.submit(run_one, config, task, 0, "nP", 0, pure=False, workers=[w])
                   for w in client.scheduler_info()["workers"]])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per trial")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    from contextlib import ExitStack

    from ddteleop.runner import dask_client, local_cores, task_data
    from ddteleop.study import run_one

    configs = _configs(args.trials, args.duration)
    task = task_data(configs[0].task())
    load_before = os.getloadavg()
    run_one(configs[0], task, 0, "nP", 0)  # warm-up: imports, caches
    with ExitStack() as stack:
        clients, startup = {}, {}
        for workers in (1, 2):
            t0 = time.perf_counter()
            clients[workers] = stack.enter_context(dask_client(workers=workers))
            startup[workers] = time.perf_counter() - t0
            _warm_up(clients[workers], configs[0], task)
        base_wall = base_cpu = sim = 0.0
        runs = {1: [0.0, 0.0], 2: [0.0, 0.0]}
        for _ in range(args.rounds):
            w, c, s_ = in_process(configs, task)
            base_wall, base_cpu, sim = base_wall + w, base_cpu + c, sim + s_
            for workers, client in clients.items():
                w, c = on_cluster(client, configs, task)
                runs[workers][0] += w
                runs[workers][1] += c
    load_after = os.getloadavg()
    one, two = ({"workers": k, "wall_s": runs[k][0], "cpu_s": runs[k][1], "startup_s": startup[k],
                 "trials_per_s": args.trials * args.rounds / runs[k][0]} for k in (1, 2))

    n = args.trials * args.rounds
    overhead_wall = one["wall_s"] / base_wall - 1
    overhead_cpu = one["cpu_s"] / base_cpu - 1
    ratio = two["trials_per_s"] / one["trials_per_s"]
    efficiency = ratio / 2
    # simulated seconds per wall second on 2 workers, scaled to the example's trials
    example_sim = EXAMPLE_TRIALS * MEAN_TRIAL_SIMULATED_S
    per_worker_rate = sim / one["wall_s"]
    projected_2 = example_sim / (sim / two["wall_s"])
    projected_64 = example_sim / (per_worker_rate * 64 * efficiency)
    result = {
        "trials": n, "rounds": args.rounds, "duration_s": args.duration, "simulated_s": sim, "cores": local_cores(),
        "in_process": {"wall_s": base_wall, "cpu_s": base_cpu, "trials_per_s": n / base_wall},
        "workers_1": one, "workers_2": two,
        "ratio_2_over_1": ratio, "target_ratio": 1.8,
        "overhead_per_trial_wall": overhead_wall, "overhead_per_trial_cpu": overhead_cpu,
        "overhead_per_trial_wall_s": (one["wall_s"] - base_wall) / n, "target_overhead": 0.05,
        "example_trials": EXAMPLE_TRIALS, "example_simulated_s": example_sim,
        "projected_example_wall_s_2_cores": projected_2, "projected_example_wall_s_64_cores": projected_64,
        "load_average_before": load_before, "load_average_after": load_after,
    }
    print(f"load avg : {load_before[0]:.2f} before, {load_after[0]:.2f} after ({local_cores()} cores)")
    print(f"trials   : {args.rounds} rounds of {args.trials} x {args.duration:g} s simulated (nP, subjects "
          f"0..{min(args.trials, 12) - 1}) each way")
    print(f"in-process: {n / base_wall:.3f} trials/s ({base_wall:.1f} s wall, {base_cpu:.1f} s CPU)")
    for r in (one, two):
        print(f"{r['workers']} worker{'s' if r['workers'] > 1 else ' '}: {r['trials_per_s']:.3f} trials/s "
              f"({r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU of the workers; cluster up in {r['startup_s']:.1f} s)")
    print(f"ratio 2/1 : x{ratio:.2f} (target >= 1.8)")
    print(f"overhead  : {overhead_wall * 100:+.1f} % wall, {overhead_cpu * 100:+.1f} % CPU per trial against "
          f"in-process ({(one['wall_s'] - base_wall) / n * 1e3:+.0f} ms wall per trial; target <= 5 %)")
    print(f"example   : {EXAMPLE_TRIALS} trials, {example_sim:.0f} s simulated: ~{projected_2 / 3600:.2f} h on 2 cores, "
          f"~{projected_64 / 60:.1f} min on 64")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
