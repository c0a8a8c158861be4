"""Calibrate the emulated population on the paper's calibration findings (``../shared/paper/calibration.md``).

    bash scripts/background.sh .venv/bin/python bench/calibrate.py --out DIR [--seeds 0] [--subjects 12] [--laps 1]
        [--jobs 1] [--grid drift_coefficient_s=0.05:0.15,0.1:0.3 --grid margin_sd=1:3,2:4 ...]
    bash scripts/background.sh .venv/bin/python bench/calibrate.py --summarize DIR1 DIR2 ...   # studies' stats.json (or stats files)

The free parameters are the *ranges* the population is drawn from (``subjects.DRAW_RANGES``), not
one value per person and not one knob per finding: each ``--grid NAME=LOW:HIGH,LOW:HIGH`` lists
candidate ranges of one drawn parameter, and the search is the full grid of their product. Each
point runs the study (every subject in every condition, one trial after another, as ``ddteleop
study`` runs a trial; ``ddteleop.study.study_in_process``) with the population drawn from those
ranges, and scores it; ``--jobs N`` runs N such studies (points or seeds) at once as Dask tasks on
local worker processes, with the same results:

    objective = reproduced findings / judged findings - 0.1 x mean |r_emulated - r_paper| (effort)

the first term counting the findings of ``ddteleop/calibration.py`` (direction and significance
by Wilcoxon-Holm, TOST, off-path error above the obstacles' radius), the second the distance of the
effort effect sizes from the magnitudes Table 4 of calibration.md gives for all ten pairs (the
only magnitudes it states); averaged over ``--seeds`` populations. ``DIR/calibration.json`` holds
every point, ``DIR/calibration.md`` the table, best first, with the drawn values' spread at the best,
``DIR/stats-I-seedN.json`` point I's study statistics on seed N (``--summarize`` takes these files
as well as study directories).

``--summarize`` reads studies already run (``ddteleop study --seed N --out DIR``) and prints, per
study, the findings reproduced and each measure's medians, and the spread of the medians across them.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# calibration.md, Table 4: effect size r of the effort difference for each pair
EFFORT_R = {("nP", "Tk"): 0.165, ("nP", "In"): 0.141, ("Tk", "In"): 0.318, ("nP", "Ha"): 0.424,
            ("Tk", "Ha"): 0.259, ("In", "Ha"): 0.495, ("nP", "Na"): 0.766, ("Tk", "Na"): 0.837,
            ("In", "Na"): 0.790, ("Ha", "Na"): 0.849}
MEASURES = ("rms_on_path_m", "rms_off_path_m", "map_effort_W")


def parse_grid(specs) -> dict[str, list[tuple[float, float]]]:
    from services.operator.subjects import DRAW_RANGES

    grid = {}
    for spec in specs:
        name, _, values = spec.partition("=")
        if name not in DRAW_RANGES or not values:
            raise SystemExit(f"--grid {spec!r}: NAME=LOW:HIGH[,LOW:HIGH...] with NAME one of {', '.join(DRAW_RANGES)}")
        grid[name] = [tuple(float(x) for x in v.split(":")) for v in values.split(",")]
    return grid


def effort_r_distance(stats) -> float:
    rows = (stats.get("measures") or {}).get("map_effort_W", {}).get("posthoc") or []
    d = []
    for row in rows:
        key = (row["a"], row["b"]) if (row["a"], row["b"]) in EFFORT_R else (row["b"], row["a"])
        if key in EFFORT_R and row.get("r") is not None:
            d.append(abs(abs(row["r"]) - EFFORT_R[key]))
    return sum(d) / len(d) if d else 1.0


def medians(stats) -> dict:
    out = {}
    for m in MEASURES:
        d = (stats.get("measures") or {}).get(m, {}).get("descriptives") or {}
        out[m] = {c: v.get("median") for c, v in d.items()}
    return out


def drawn_spread(names, seed: int, subjects: int) -> dict:
    """Median, min and max over the study's subjects of each calibrated parameter (and the partner's)."""
    import numpy as np

    from services.operator.subjects import expert_partner, study_subjects

    people = study_subjects(seed, subjects)
    out = {}
    for name in names:
        v = np.array([getattr(p, name) for p in people])
        out[name] = {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()),
                     "partner": getattr(expert_partner(seed), name)}
    return out


def point_studies(combos, seeds, args):
    """Yields each point's study statistics on each seed (a list per point, in order): one after
    another in this process, or with ``--jobs N`` > 1 as Dask tasks on N local worker processes,
    all submitted at once (a point on a seed is one task: its trials run in order, as here)."""
    from ddteleop.study import study_in_process

    if args.jobs <= 1:
        for ranges in combos:
            yield [study_in_process(seed, args.subjects, args.laps, args.set, ranges) for seed in seeds]
        return
    from ddteleop.runner import dask_client

    with dask_client(workers=args.jobs) as client:
        futures = [[client.submit(study_in_process, seed, args.subjects, args.laps, args.set, ranges, pure=False)
                    for seed in seeds] for ranges in combos]
        for point in futures:
            yield client.gather(point)


def calibrate(args) -> int:
    from ddteleop.study import write_stats
    from services.operator.subjects import draw_ranges, population

    grid = parse_grid(args.grid)
    seeds = [int(s) for s in args.seeds.split(",")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    names = list(grid)
    points = []
    t0 = time.perf_counter()
    combos = [dict(zip(names, combo)) for combo in itertools.product(*(grid[n] for n in names))]
    for ranges, studies in zip(combos, point_studies(combos, seeds, args)):
        per_seed = []
        for seed, stats in zip(seeds, studies):
            write_stats(out / f"stats-{len(points)}-seed{seed}.json", stats)
            cal = stats["calibration"]
            per_seed.append({"seed": seed, "reproduced": cal["reproduced"], "judged": cal["judged"],
                             "effort_r_distance": effort_r_distance(stats), "medians": medians(stats),
                             "missed": [r["finding"] + " (" + r["family"] + ")" for r in cal["findings"]
                                        if r["reproduced"] is False]})
        with population(ranges):
            spread = drawn_spread(names, seeds[0], args.subjects)
        share = sum(s["reproduced"] / s["judged"] for s in per_seed) / len(per_seed)
        dist = sum(s["effort_r_distance"] for s in per_seed) / len(per_seed)
        point = {"ranges": ranges, "objective": share - 0.1 * dist, "reproduced_share": share,
                 "effort_r_distance": dist, "seeds": per_seed, "drawn": spread}
        points.append(point)
        print(f"{json.dumps(ranges)}: {[s['reproduced'] for s in per_seed]} of {per_seed[0]['judged']}, "
              f"effort r distance {dist:.3f}, objective {point['objective']:.3f} "
              f"({time.perf_counter() - t0:.0f} s); missed on seed {seeds[0]}: {'; '.join(per_seed[0]['missed'])}",
              flush=True)
    points.sort(key=lambda p: -p["objective"])
    current = {n: draw_ranges()[n][:2] for n in names}
    (out / "calibration.json").write_text(json.dumps({"grid": grid, "seeds": seeds, "subjects": args.subjects,
                                                      "laps": args.laps, "set": args.set, "current": current,
                                                      "points": points}, indent=1))
    lines = [f"# Calibration grid ({len(points)} points, seeds {args.seeds}, {args.subjects} subjects, "
             f"{args.laps:g} lap)", "", "| " + " | ".join(names) + " | reproduced | effort r dist | objective |",
             "|" + "---|" * (len(names) + 3)]
    for p in points:
        cells = [f"{lo:g}-{hi:g}" for lo, hi in (p["ranges"][n] for n in names)]
        rep = ", ".join(f"{s['reproduced']}/{s['judged']}" for s in p["seeds"])
        lines.append(f"| {' | '.join(cells)} | {rep} | {p['effort_r_distance']:.3f} | {p['objective']:.3f} |")
    best = points[0]
    lines += ["", "Best point, drawn values (median, min-max over the subjects; the partner):", ""]
    for n, v in best["drawn"].items():
        lines.append(f"- `{n}`: {v['median']:.3g} ({v['min']:.3g}-{v['max']:.3g}); partner {v['partner']:.3g}")
    lines += ["", "Missed at the best point: " + "; ".join(best["seeds"][0]["missed"]), ""]
    (out / "calibration.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


def summarize(dirs) -> int:
    import numpy as np

    per = []
    for d in dirs:
        path = Path(d) if Path(d).is_file() else Path(d) / "stats.json"
        stats = json.loads(path.read_text())
        cal = stats["calibration"]
        seed = (stats.get("run") or {}).get("seed")
        per.append((d, seed, cal, medians(stats)))
        print(f"{d} (seed {seed}): {cal['reproduced']} of {cal['judged']} calibration findings "
              f"({100 * cal['reproduced'] / cal['judged']:.0f} %)")
    print("\nmedians across the studies (min-max):")
    for m in MEASURES:
        scale = 1e3 if m.endswith("_m") else 1.0
        unit = "mm" if m.endswith("_m") else "W"
        cells = []
        for c in ("nP", "Tk", "In", "Ha", "Na"):
            v = [p[3][m].get(c) for p in per if p[3][m].get(c) is not None]
            if v:
                cells.append(f"{c} {np.min(v) * scale:.3g}-{np.max(v) * scale:.3g}")
        print(f"  {m} ({unit}): " + ", ".join(cells))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", metavar="DIR")
    p.add_argument("--seeds", default="0", help="population seeds each point is scored on (comma-separated)")
    p.add_argument("--subjects", type=int, default=12)
    p.add_argument("--laps", type=float, default=1.0)
    p.add_argument("--grid", action="append", default=[], metavar="NAME=LOW:HIGH,...")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="a configuration override for every trial")
    p.add_argument("--jobs", type=int, default=1, help="local Dask worker processes, one point on one seed "
                   "each at a time (default 1: every study in this process)")
    p.add_argument("--summarize", nargs="+", metavar="DIR", help="summarise studies already run (their "
                   "directories, or stats JSON files such as a grid's stats-I-seedN.json)")
    args = p.parse_args(argv)
    if args.summarize:
        return summarize(args.summarize)
    if not args.out or not args.grid:
        p.error("--out and at least one --grid are needed (or --summarize)")
    return calibrate(args)


if __name__ == "__main__":
    sys.exit(main())
