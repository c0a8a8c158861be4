"""``ddteleop sweep`` on Dask: the same table on every cluster and as the study's runner gives it,
resumption after a killed worker and an interrupted client, and a failing trial kept apart.

One small sweep throughout (2 x 2 grid x 2 subjects x 2 conditions, 0.5 s trials). Real ``dask
scheduler`` and ``dask worker`` processes listen on 127.0.0.1 on free ports; the tests stop each by
its pid, even on failure.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from ddteleop.cli import build_parser
from ddteleop.config import load_config
from ddteleop.ports import free_port, wait_port
from ddteleop.study import run_one

VENV_BIN = Path(sys.executable).parent
GRID = ["--grid", "dd.mu=2,20", "--grid", "links.delay_ms=0,100"]
DESIGN = ["--subjects", "2", "--conditions", "nP,Tk", "--duration", "0.5", "--seed", "3"]
N_TRIALS = 16


def sweep_args(out, *extra):
    return build_parser().parse_args(["sweep", *GRID, *DESIGN, "--out", str(out), *extra])


def run_sweep(out, *extra, trial_fn=run_one) -> int:
    from ddteleop.sweep import main

    return main(sweep_args(out, *extra), trial_fn=trial_fn)


def read_table(out) -> pd.DataFrame:
    return pd.read_parquet(Path(out) / "trials.parquet")


def journal_lines(out) -> list[dict]:
    return [json.loads(line) for line in (Path(out) / "journal.jsonl").read_text().splitlines()]


def _start(argv, log: Path, env=None):
    with log.open("w") as fh:  # a file, not a pipe: nothing blocks on a full pipe nobody reads
        return subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, env={**os.environ, **(env or {})},
                                start_new_session=True)


def _sigint_ignored(argv) -> list[str]:
    """``argv`` started with SIGINT ignored, as a shell without job control starts ``cmd &``
    (``exec`` keeps an ignored signal ignored; the pid is ``argv``'s own)."""
    return ["/bin/sh", "-c", 'trap "" INT && exec "$@"', "sh", *argv]


def _stop(proc):
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


class DaskCluster:
    """``dask scheduler`` and ``dask worker`` processes on loopback, each stopped by its pid."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.procs: list[subprocess.Popen] = []
        self.scheduler = _start([str(VENV_BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                 "--no-dashboard", "--dashboard-address", f"127.0.0.1:{free_port()}"], tmp / "scheduler.log")
        self.procs.append(self.scheduler)
        wait_port(self.port, self.scheduler, timeout_s=60, what="dask scheduler")

    def add_worker(self, name: str) -> subprocess.Popen:
        # no nanny: the pid is the worker itself, so killing it kills the worker and nothing is left
        proc = _start([str(VENV_BIN / "dask"), "worker", self.address, "--host", "127.0.0.1", "--nthreads", "1",
                       "--no-nanny", "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--name", name,
                       "--local-directory", str(self.tmp / name)], self.tmp / f"{name}.log",
                      env={"DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"})
        self.procs.append(proc)
        return proc

    def wait_for_workers(self, n: int) -> None:
        from distributed import Client

        with Client(self.address, timeout="60s") as client:
            client.wait_for_workers(n, timeout=120)

    def close(self):
        for proc in reversed(self.procs):
            _stop(proc)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = DaskCluster(tmp_path_factory.mktemp("dask"))
    try:
        c.add_worker("w1")
        c.add_worker("w2")
        c.wait_for_workers(2)
        yield c
    finally:
        c.close()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The sweep on an embedded LocalCluster of 2 workers, with its statistics and report."""
    out = tmp_path_factory.mktemp("sweep_local2")
    assert run_sweep(out, "--jobs", "2") == 0
    return out


def _same(a: pd.DataFrame, b: pd.DataFrame, check_dtype: bool = True) -> None:
    """Equal column by column, floats bit for bit (NaN where the other has NaN)."""
    assert list(a.columns) == list(b.columns)
    assert len(a) == len(b)
    pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True), check_exact=True,
                                  check_dtype=check_dtype)


def test_sweep_writes_the_table_stats_and_report(reference):
    table = read_table(reference)
    assert len(table) == N_TRIALS and set(table["status"]) == {"ok"}
    assert list(table.columns[:3]) == ["point", "dd.mu", "links.delay_ms"]
    assert sorted(set(zip(table["dd.mu"], table["links.delay_ms"]))) == [(2, 0), (2, 100), (20, 0), (20, 100)]
    assert table["key"].nunique() == N_TRIALS
    # the CSV twin holds the same numbers, floats at full precision
    csv = pd.read_csv(reference / "trials.csv", keep_default_na=False, na_values=[""])
    for col in ("rms_on_path_m", "internal_force_off_N", "map_effort_W"):
        assert csv[col].tolist() == table[col].tolist()
    for p in range(4):
        stats = json.loads((reference / "points" / f"{p:03d}" / "stats.json").read_text())
        assert stats["n_trials"] == 4 and set(stats["hypotheses"]) == {"H1", "H2", "H3"}
        assert stats["run"]["point"] == {"dd.mu": [2, 2, 20, 20][p], "links.delay_ms": [0, 100, 0, 100][p]}
    report = (reference / "report.md").read_text()
    for stem in ("fig_dd_mu", "fig_links_delay_ms", "fig_heat_dd_mu_links_delay_ms"):
        assert f"{stem}.png" in report
        assert (reference / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert b"<svg" in (reference / f"{stem}.svg").read_bytes()[:400]


def _assert_loopback_only(client) -> None:
    """The runner's LocalCluster: every address it has, and every socket its processes listen on,
    on 127.0.0.1."""
    import psutil

    info = client.scheduler_info()
    assert info["address"].startswith("tcp://127.0.0.1:")
    assert info["workers"] and all(w.startswith("tcp://127.0.0.1:") for w in info["workers"])
    assert client.dashboard_link.startswith("http://127.0.0.1:")
    me = psutil.Process()
    listening = [c.laddr for p in [me] + me.children(recursive=True)
                 for c in p.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
    assert listening and all(addr.ip == "127.0.0.1" for addr in listening), listening


def test_same_table_on_one_worker_on_a_dask_cluster_and_from_the_study_runner(reference, cluster, tmp_path):
    from ddteleop.runner import dask_client

    expected = read_table(reference)
    with dask_client(workers=1, dashboard=True) as one_worker:  # the runner's LocalCluster, of one worker
        _assert_loopback_only(one_worker)
        assert run_sweep(tmp_path / "one", "--scheduler", one_worker.scheduler_info()["address"], "--no-report") == 0
    _same(read_table(tmp_path / "one"), expected)
    assert run_sweep(tmp_path / "cluster", "--scheduler", cluster.address, "--no-report") == 0
    _same(read_table(tmp_path / "cluster"), expected)

    # the study's runner on the same trials: each grid point as a study with its --set overrides
    from ddteleop import study

    for (mu, delay), point in expected.groupby(["dd.mu", "links.delay_ms"]):
        args = build_parser().parse_args(["study", *DESIGN, "--set", f"dd.mu={mu}", "--set", f"links.delay_ms={delay}",
                                          "--out", str(tmp_path / "study"), "--scheduler", cluster.address])
        _, plan = study.study_plan(args, 3, ["nP", "Tk"])
        rows, _, _, _, _ = study._run_on_dask(args, load_config().task(), None, plan, {}, time.perf_counter())
        rows.sort(key=lambda r: (r["subject"], r["order"]))
        point = point.sort_values(["subject", "order"])
        assert len(rows) == len(point) == 4
        for row, (_, want) in zip(rows, point.iterrows()):
            for col in ("subject", "condition", "order") + study.ROW_MEASURES + ("duration_s", "laps", "mean_stiffness_N_m",
                                                                                 "end_reason"):
                a, b = want[col], row[col]
                assert a == b or (math.isnan(a) and math.isnan(b)), (mu, delay, col, a, b)


def test_resume_after_a_killed_worker_and_an_interrupted_client(reference, cluster, tmp_path):
    out = tmp_path / "resume"
    extra = cluster.add_worker("w3")
    cluster.wait_for_workers(3)
    log = tmp_path / "client.log"
    # started as a script's background job would be: SIGINT must interrupt it all the same
    client = _start(_sigint_ignored([sys.executable, "-m", "ddteleop.cli", "sweep", *GRID, *DESIGN, "--out", str(out),
                                     "--scheduler", cluster.address, "--no-report"]), log)
    try:
        journal = out / "journal.jsonl"
        deadline = time.monotonic() + 120
        while not (journal.exists() and journal.read_text().count("\n") >= 1):
            assert client.poll() is None, log.read_text()
            assert time.monotonic() < deadline, "no trial finished"
            time.sleep(0.02)
        # w3 is frozen holding a trial (running it, or given it when it asked for more), so the
        # sweep cannot finish before the client is interrupted; then w3 is killed mid-trial
        os.kill(extra.pid, signal.SIGSTOP)
        os.kill(client.pid, signal.SIGINT)
        try:
            status = client.wait(timeout=120)  # a hang guard: the client takes ~1 s
        except subprocess.TimeoutExpired:
            pytest.fail("the interrupted client did not exit:\n" + log.read_text())
        assert status == 130, log.read_text()
        os.kill(extra.pid, signal.SIGKILL)
        extra.wait(timeout=30)
    finally:
        _stop(client)
        _stop(extra)
    first = journal_lines(out)
    assert 1 <= len(first) < N_TRIALS

    assert run_sweep(out, "--scheduler", cluster.address, "--no-report") == 0
    lines = journal_lines(out)
    keys = [entry["key"] for entry in lines]
    assert len(keys) == len(set(keys)) == N_TRIALS  # every trial exactly once
    assert all(entry["status"] == "ok" for entry in lines)
    _same(read_table(out), read_table(reference))


def test_a_line_cut_short_by_a_crash_loses_no_later_line(tmp_path):
    from ddteleop.sweep import Journal, read_journal

    path = tmp_path / "journal.jsonl"
    path.write_text(json.dumps({"key": "a", "status": "ok"}) + "\n" + '{"key": "b", "sta')
    journal = Journal(path)
    journal.write({"key": "c", "status": "ok"})
    journal.close()
    assert sorted(read_journal(path)) == ["a", "c"]


def failing_trial(marker: Path):
    """The study's trial, except that subject 1's Tk trials at dd.mu=20 always raise, and subject 0's
    nP trial at dd.mu=2 and no delay raises on its first attempt only (``marker`` tells them apart).
    A closure, so it travels to the workers by value."""

    def trial(config, task, subject, condition, order, code):
        if subject == 1 and condition == "Tk" and config.dd.mu == 20:
            raise ValueError("injected failure")
        if subject == 0 and condition == "nP" and config.dd.mu == 2 and config.links["command"].delay_ms == 0:
            if not marker.exists():
                marker.write_text("1")
                raise OSError("first attempt fails")
        return run_one(config, task, subject, condition, order, code)

    return trial


def test_a_failing_trial_is_recorded_retried_once_and_the_rest_finish(reference, cluster, tmp_path):
    out = tmp_path / "failing"
    assert run_sweep(out, "--scheduler", cluster.address, "--no-report",
                     trial_fn=failing_trial(tmp_path / "marker")) == 1
    table = read_table(out)
    failed = table[table["status"] == "failed"]
    assert len(table) == N_TRIALS and len(failed) == 2  # subject 1's Tk at both delays of dd.mu=20
    assert set(failed["subject"]) == {1} and set(failed["condition"]) == {"Tk"} and set(failed["dd.mu"]) == {20}
    assert all("ValueError: injected failure" in e for e in failed["error"])
    assert failed["rms_on_path_m"].isna().all()
    by_key = {e["key"]: e for e in journal_lines(out)}
    for key in failed["key"]:
        assert by_key[key]["attempts"] == 2 and len(by_key[key]["errors"]) == 2
    retried = [e for e in by_key.values() if e["status"] == "ok" and e["attempts"] == 2]
    assert len(retried) == 1 and "OSError: first attempt fails" in retried[0]["errors"][0]
    ok = table[table["status"] == "ok"].reset_index(drop=True)
    # the failed rows' empty cells make integer columns float in this table: the values still match
    _same(ok, read_table(reference).set_index("key").loc[ok["key"]].reset_index()[list(ok.columns)], check_dtype=False)



def test_grid_axes_presets_zip_and_bad_axes_are_clear():
    from services.common.config import ConfigError
    from ddteleop.sweep import grid_points, parse_axis, plan_sweep, point_overrides
    from ddteleop.runner import task_data

    mu, reward = parse_axis("dd.mu=2,5.5"), parse_axis("reward=nP,Tk,In")
    assert (mu.key, mu.values) == ("dd.mu", (2, 5.5))
    assert (reward.key, reward.values) == ("dd.preset", ("nP", "Tk", "In"))
    assert grid_points([mu, reward]) == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]
    assert point_overrides([mu, reward], (1, 2)) == ["dd.mu=5.5", "dd.preset=In"]
    assert grid_points([parse_axis("dd.k_T=-1,-0.5"), parse_axis("dd.k_I=0.5,1")], zipped=True) == [(0, 0), (1, 1)]
    for bad, why in (("dd.mu", "must look like"), ("mu=1,2", "not a section.field"), ("trial.seed=1,2", "set per trial"),
                     ("dd.mu=1,,2", "empty value"), ("dd.mu=1,1", "appears twice")):
        with pytest.raises(ConfigError, match=why):
            parse_axis(bad)
    with pytest.raises(ConfigError, match="same number of values"):
        grid_points([mu, reward], zipped=True)
    # an impossible value is refused before any trial runs, naming the grid point and the parameter
    args = sweep_args("unused", "--grid", "dd.k_low=-5")
    axes = [parse_axis(g) for g in args.grid]
    with pytest.raises(ConfigError, match=r"grid point .*dd.k_low=-5.*dd\.k_low"):
        plan_sweep(args, axes, grid_points(axes), task_data(load_config().task()))
    # reward= sets the DD preset of every condition, Tk's slopes here
    args = sweep_args("unused", "--grid", "reward=Tk")
    axes = [parse_axis(g) for g in args.grid[-1:]]
    plan = plan_sweep(args, axes, grid_points(axes), task_data(load_config().task()))
    assert {(t.config.dd.k_T, t.config.dd.k_I) for t in plan} == {(-1.0, 0.5)}
