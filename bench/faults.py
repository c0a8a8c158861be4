"""Fault injection matrix: kill -9 and SIGSTOP of each process of a launched trial, at three delays.

    .venv/bin/python bench/faults.py [--delays-ms 0,100,500] [--targets router,master,...] [--faults kill,stop]
                                     [--at-s 5] [--stop-s 2] [--json F] [--out DIR]

Each cell (``ddteleop/faults.py`` ``run_fault``) launches a Tk trial (``ddteleop launch``, real
processes over Zenoh), and ``--at-s`` seconds into it either kills the target with SIGKILL or
stops it with SIGSTOP for ``--stop-s`` seconds and continues it. Per cell: what the conductor
detected (kind, service, seconds after the fault), the slave's hold latency after the last
command's arrival and its drift while held, the launcher's exit status, orphans, whether
``metrics.json`` was written and how far the recording reaches.

Targets (issue 12): a death named within 1 s, a hang within 0.5 s of the silence that defines it;
the slave holding within 50 ms of the last command's arrival, drifting < 1 mm; no orphans;
metrics.json always written; the recording readable. Exit status 0 when the matrix ran, whatever
the figures.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from ddteleop.faults import FAULTS, TARGETS, run_fault  # noqa: E402


def _fmt(v, spec="{:.3f}"):
    return "-" if v is None else spec.format(v)


def row(cell: dict) -> str:
    d = cell["detected"] or {}
    rec = cell["recording"]
    reach = rec.get("reach_after_fault_s") if rec.get("readable") else None
    return (f"| {cell['fault']} | {cell['target']} | {cell['delay_ms']:g} | {d.get('kind', 'none')} "
            f"{d.get('service') or ''} | {_fmt(cell['detected_s_after_fault'], '{:.2f}')} | "
            f"{_fmt(cell['slave_hold_after_s'] and cell['slave_hold_after_s'] * 1e3, '{:.1f}')} | "
            f"{_fmt(cell['slave_drift_mm'], '{:.3f}')} | {cell['exit_code']} | {cell['orphans']} | "
            f"{'yes' if cell['metrics_written'] else 'NO'} | "
            f"{'yes' if rec.get('readable') else 'NO'} ({_fmt(reach, '{:+.2f}')} s) |")


HEADER = ("| fault | target | D ms | detected | after fault s | slave hold ms | drift mm | exit | orphans | "
          "metrics | recording (reach) |\n|---|---|---|---|---|---|---|---|---|---|---|")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--delays-ms", default="0,100,500")
    p.add_argument("--targets", default=",".join(TARGETS))
    p.add_argument("--faults", default=",".join(FAULTS))
    p.add_argument("--at-s", type=float, default=5.0)
    p.add_argument("--stop-s", type=float, default=2.0)
    p.add_argument("--json", metavar="F", default=None)
    p.add_argument("--out", metavar="DIR", default=None, help="keep each cell's trial here (default: a temporary dir)")
    a = p.parse_args(argv)
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="faults"))
    cells = []
    t0 = time.perf_counter()
    print(HEADER, flush=True)
    try:
        for delay in (float(x) for x in a.delays_ms.split(",")):
            for target in a.targets.split(","):
                for fault in a.faults.split(","):
                    try:
                        cell = run_fault(fault, target, delay, out / f"{fault}-{target}-{delay:g}",
                                         at_s=a.at_s, stop_s=a.stop_s)
                    except (RuntimeError, TimeoutError) as exc:  # a trial that never ran: its row says why
                        cells.append({"fault": fault, "target": target, "delay_ms": delay, "error": str(exc)[-500:]})
                        print(f"| {fault} | {target} | {delay:g} | ERROR: {str(exc).splitlines()[0][:120]} |", flush=True)
                        continue
                    cells.append(cell)
                    print(row(cell), flush=True)
    finally:
        if not a.out:
            shutil.rmtree(out, ignore_errors=True)
    print(f"{len(cells)} cells in {time.perf_counter() - t0:.0f} s")
    if a.json:
        Path(a.json).write_text(json.dumps({"cells": cells, "at_s": a.at_s, "stop_s": a.stop_s}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
