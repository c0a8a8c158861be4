"""The study's report: trials.csv, and report.md with the paper's tables and figures redone.

``write_report`` turns the per-trial rows and ``stats.run_all``'s result into ``report.md``:
Tables 1-4 (Holm-corrected Wilcoxon p and r per pair of conditions, on and off path, one table per
measure family), boxplots like Figs. 7-9, the DTW figure like Fig. 10, Fig. 5-style response plots
(k⊥, p_I and Δw over a trial, off-path windows shaded), and the verdicts on H1-H3 as ``stats``
states them. Figures are PNGs drawn on matplotlib's Agg canvas (no pyplot, no global backend).
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ddteleop import calibration
from ddteleop import stats as st

TRIAL_COLUMNS = (
    "subject",
    "condition",
    "rms_on_path_m",
    "rms_off_path_m",
    "internal_force_on_N",
    "internal_force_off_N",
    "pd_diff",
    "map_effort_W",
)

FAMILY_TITLES = {
    "tracking_error": ("Tracking error RMS(e)", "m"),
    "internal_force": ("Internal force mean |f_i|", "N"),
    "pd_diff": ("Physical dominance difference PD_diff", "-"),
    "effort": ("Power-based effort MAP_T", "W"),
}
LOCATION_TITLES = {"on": "on path", "off": "off path", "all": "whole trial"}


# ---------------------------------------------------------------- trials.csv

def _is_sequence(value) -> bool:
    return isinstance(value, (list, tuple, dict, np.ndarray))


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (float, np.floating)):
        return repr(float(value)) if math.isfinite(value) else ""
    return str(value)


def write_trials_csv(path, rows: Sequence[Mapping]) -> list[str]:
    """Write ``trials.csv``: ``TRIAL_COLUMNS`` first, then every other scalar column in first-seen order.

    Columns holding sequences (e.g. ``pd12_series_10hz``) are left out: they do not fit a cell and
    the runner keeps them elsewhere. NaN and ``None`` are written as empty cells. Returns the columns.
    """
    extra: list[str] = []
    for row in rows:
        for key, value in row.items():
            if key not in TRIAL_COLUMNS and key not in extra and not _is_sequence(value):
                extra.append(key)
    sequence_cols = {k for row in rows for k, v in row.items() if _is_sequence(v)}
    columns = list(TRIAL_COLUMNS) + [k for k in extra if k not in sequence_cols]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(c)) for c in columns])
    return columns


def read_trials_csv(path) -> list[dict[str, str]]:
    """Rows of a ``trials.csv`` as strings; ``stats`` reads empty cells as "not measured"."""
    with Path(path).open(newline="") as fh:
        return list(csv.DictReader(fh))


def write_stats_json(path, stats: Mapping) -> None:
    """``stats.json``: strict JSON (``run_all`` already turned NaN into null)."""
    Path(path).write_text(json.dumps(stats, indent=1, allow_nan=False) + "\n")


# ---------------------------------------------------------------- formatting

def fmt_p(p) -> str:
    if p is None:
        return "n/a"
    return "<0.001" if p < 0.001 else f"{p:.3f}"


def p_is(p) -> str:
    """'p = 0.012' or 'p < 0.001' for running text."""
    return "p = n/a" if p is None else "p < 0.001" if p < 0.001 else f"p = {p:.3f}"


def fmt_num(x, digits: int = 3) -> str:
    return "n/a" if x is None else f"{x:.{digits}g}"


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_").lower() or "trace"


def _table(header: Sequence[str], body: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return lines


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


# ---------------------------------------------------------------- figures

def boxplot_family(path: Path, rows, family: str, measures: Mapping[str, Mapping],
                   conditions: Sequence[str]) -> Figure:
    """Figs. 7-9 style: one panel per location, one box per condition (every finite value)."""
    columns = st.FAMILIES[family]
    present = [(loc, m) for loc, m in columns.items() if m in measures]
    title, unit = FAMILY_TITLES.get(family, (family, ""))
    fig = _new_figure(4.2 * max(1, len(present)), 3.6)
    for i, (location, measure) in enumerate(present, start=1):
        ax = fig.add_subplot(1, len(present), i)
        table = st.subject_table(rows, measure, conditions)
        data = [[by_c[c] for by_c in table.values() if c in by_c] for c in conditions]
        positions = [j for j, d in enumerate(data, start=1) if d]
        if positions:
            ax.boxplot([data[j - 1] for j in positions], positions=positions)
        ax.set_xticks(range(1, len(conditions) + 1), [f"{c}\n(n={len(d)})" for c, d in zip(conditions, data)])
        ax.set_title(f"{LOCATION_TITLES.get(location, location)}")
        ax.set_ylabel(f"{measure} [{unit}]")
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(title)
    width = 4.2 * max(1, len(present))
    # Fixed margins (in inches where it matters): tight_layout would cost a full extra draw.
    fig.subplots_adjust(left=0.85 / width, right=1 - 0.15 / width, bottom=0.2, top=0.84, wspace=0.3)
    fig.savefig(path)
    return fig


def dtw_figure(path: Path, dtw: Mapping) -> Figure:
    """Fig. 10 style: DTW distance of each DD variant's PD12 series to Ha's, per subject."""
    variants = dtw["variants"]
    data = [[d[c] for d in dtw["distances"].values()] for c in variants]
    fig = _new_figure(5.0, 3.8)
    ax = fig.add_subplot(1, 1, 1)
    if any(data):
        ax.boxplot(data, positions=range(1, len(variants) + 1))
        for j, values in enumerate(data, start=1):
            ax.plot(np.full(len(values), j, dtype=float), values, "o", alpha=0.4, markersize=4)
    ax.set_xticks(range(1, len(variants) + 1), variants)
    ax.set_ylabel(f"DTW distance of PD12 to {dtw['reference']}")
    anova = dtw["anova"]
    ax.set_title(f"RM-ANOVA F = {fmt_num(anova['F'])}, {p_is(anova['p'])}, n = {dtw['n_complete']}")
    ax.grid(axis="y", alpha=0.3)
    fig.subplots_adjust(left=0.15, right=0.97, bottom=0.09, top=0.91)
    fig.savefig(path)
    return fig


def response_figure(path: Path, name: str, trace: Mapping) -> Figure:
    """Fig. 5 style: stiffness k⊥, probability p_I and evidence Δw over a trial, off-path shaded."""
    t = np.asarray(trace["t_s"], dtype=float)
    panels = (("stiffness_N_m", "k⊥ [N/m]"), ("p_interaction", "p_I"), ("delta_w", "Δw"))
    fig = _new_figure(7.0, 6.0)
    axes = [fig.add_subplot(3, 1, i) for i in (1, 2, 3)]
    for ax, (key, label) in zip(axes, panels):
        ax.plot(t, np.asarray(trace[key], dtype=float), lw=1.2)
        for t0, t1 in trace.get("off_path_windows", ()):
            ax.axvspan(t0, t1, color="tab:orange", alpha=0.2, lw=0)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[1].axhline(0.5, color="grey", ls="--", lw=0.8)  # decision threshold of eq. 5
    axes[1].set_ylim(-0.05, 1.05)
    axes[2].axhline(0.0, color="grey", ls="--", lw=0.8)
    axes[2].set_xlabel("t [s]")
    axes[0].set_title(f"{name} (off-path windows shaded)")
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.09, top=0.94, hspace=0.3)
    fig.savefig(path)
    return fig


# ---------------------------------------------------------------- report.md sections

def _verdict_lines(stats: Mapping) -> list[str]:
    h = stats["hypotheses"]
    lines = ["## Hypotheses", "",
             f"Verdicts follow from the numbers below only (alpha = {stats['alpha']}); "
             f"{stats['methods']['significance']}.", ""]
    h1 = h["H1"]
    lines.append(f"- **H1** ({h1['claim']}): **{h1['verdict']}**.")
    for location, v in h1["locations"].items():
        lines.append(f"  - {LOCATION_TITLES.get(location, location)}: {v['verdict']}: {v['reason']}.")
    h2 = h["H2"]
    lines.append(f"- **H2** (orderings produced by the reward structure): **{h2['verdict']}**.")
    for family, f in h2["families"].items():
        lines.append(f"  - {FAMILY_TITLES.get(family, (family,))[0]}, {f['claim']}: {f['verdict']}.")
        for location, v in f["locations"].items():
            lines.append(f"    - {LOCATION_TITLES.get(location, location)}: {v['verdict']}: {v['reason']}.")
    h3 = h["H3"]
    lines.append(f"- **H3** ({h3['claim']}): **{h3['verdict']}**: {h3['reason']}.")
    return lines + [""]


def _family_section(number: int, family: str, stats: Mapping, figure: str) -> list[str]:
    measures = stats["measures"]
    present = [(loc, measures[m]) for loc, m in st.FAMILIES[family].items() if m in measures]
    title, unit = FAMILY_TITLES.get(family, (family, ""))
    lines = [f"### {title}", ""]
    for location, res in present:
        fr = res["friedman"]
        normal = [c for c, n in res["normality"].items() if n["normal"] is False]
        lines.append(
            f"- {LOCATION_TITLES.get(location, location)} (`{res['measure']}`): Friedman "
            f"χ²({fr['df']}) = {fmt_num(fr['statistic'])}, {p_is(fr['p'])}, n = {res['n_complete']} "
            f"complete subjects" + (f" (dropped: {', '.join(res['dropped_subjects'])})" if res["dropped_subjects"] else "")
            + f"; Lilliefors rejects normality in: {', '.join(normal) if normal else 'none'}.")
    lines.append("")
    header = ["pair"]
    for location, _ in present:
        header += [f"{LOCATION_TITLES.get(location, location)} p", f"{LOCATION_TITLES.get(location, location)} r"]
    pairs = [(p["a"], p["b"]) for p in present[0][1]["posthoc"]] if present else []
    body = []
    for a, b in pairs:
        row = [f"{a}–{b}"]
        for _, res in present:
            entry = next(p for p in res["posthoc"] if (p["a"], p["b"]) == (a, b))
            star = "*" if entry["significant"] else ""
            row += [fmt_p(entry["p_holm"]) + star, fmt_num(entry["r"], 2)]
        body.append(row)
    lines.append(f"**Table {number}.** {title}: Wilcoxon signed-rank post-hoc tests, Holm-corrected p "
                 f"(* p < {stats['alpha']}) and r = Z/√N (r > 0: first condition larger; {stats['methods']['r_N']}).")
    lines.append("")
    lines += _table(header, body)
    lines.append("")
    desc_header = ["condition"] + [f"{LOCATION_TITLES.get(loc, loc)} median [q1, q3] ({unit})" for loc, _ in present]
    desc_body = []
    for c in stats["conditions"]:
        row = [c]
        for _, res in present:
            d = res["descriptives"][c]
            row.append(f"{fmt_num(d['median'])} [{fmt_num(d['q1'])}, {fmt_num(d['q3'])}]")
        desc_body.append(row)
    lines += _table(desc_header, desc_body)
    lines += ["", f"![{title} per condition, boxplots like Figs. 7-9]({figure})", ""]
    return lines


def _tost_lines(stats: Mapping) -> list[str]:
    body = []
    for res in stats["measures"].values():
        for t in res["tost"]:
            body.append([f"`{res['measure']}`", f"{t['a']}–{t['b']}", fmt_num(t["epsilon"]),
                         fmt_num(t["mean_diff"]), fmt_p(t["p"]), fmt_p(t["p_holm"]),
                         "yes" if t["equivalent"] else "no"])
    lines = ["## Similarity to human assistance (TOST)", "",
             f"{stats['methods']['tost']}; margin: {stats['methods']['tost_margin']}.", ""]
    return lines + _table(["measure", "pair", "ε", "diff of trimmed means", "p", "p Holm", "equivalent"], body) + [""]


def _dtw_lines(stats: Mapping, figure: str | None) -> list[str]:
    dtw = stats.get("dtw")
    lines = ["## Physical dominance over time (DTW, like Fig. 10)", ""]
    if not dtw:
        return lines + ["No PD12 series were given: DTW not computed.", ""]
    a = dtw["anova"]
    lines.append(f"{stats['methods']['dtw']}. n = {dtw['n_complete']} complete subjects"
                 + (f" (dropped: {', '.join(dtw['dropped_subjects'])})" if dtw["dropped_subjects"] else "")
                 + f"; repeated-measures ANOVA F({fmt_num(a['df_num'])}, {fmt_num(a['df_den'])}) = "
                 f"{fmt_num(a['F'])}, {p_is(a['p'])}.")
    lines.append("")
    lines += _table(["condition", "mean DTW distance", "sd", "median"],
                    [[c, fmt_num(d["mean"]), fmt_num(d["sd"]), fmt_num(d["median"])]
                     for c, d in dtw["descriptives"].items()])
    lines.append("")
    lines += _table(["pair", "t", "p", "p Holm"],
                    [[f"{e['a']}–{e['b']}", fmt_num(e["statistic"]), fmt_p(e["p"]),
                      fmt_p(e["p_holm"]) + ("*" if e["significant"] else "")] for e in dtw["posthoc"]])
    lines += ["", f"![DTW distances of the PD12 series to Ha per DD variant (like Fig. 10)]({figure})", ""]
    return lines


def write_report(out_dir, rows: Sequence[Mapping], stats: Mapping,
                 response_traces: Mapping[str, Mapping] | None = None) -> Path:
    """Write ``report.md`` and its PNG figures into ``out_dir``; returns the report's path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = list(rows)
    conditions = stats["conditions"]
    subjects = {str(r.get("subject")) for r in rows}
    lines = ["# ddteleop emulated study: report", "",
             f"{len(subjects)} subjects x {len(conditions)} conditions ({', '.join(conditions)}), "
             f"{len(rows)} trials; statistics of the paper's Sec. 6 on emulated operators.", ""]
    lines += _verdict_lines(stats)
    if stats.get("calibration"):
        lines += calibration.markdown_lines(stats["calibration"])
    lines += ["## Methods", ""] + [f"- {k}: {v}" for k, v in stats["methods"].items()] + [""]
    lines += ["## Measures (Tables 1-4, Figs. 7-9)", ""]
    number = 0
    for family in st.FAMILIES:
        if not any(m in stats["measures"] for m in st.FAMILIES[family].values()):
            continue
        number += 1
        figure = f"fig_box_{family}.png"
        boxplot_family(out / figure, rows, family, stats["measures"], conditions)
        lines += _family_section(number, family, stats, figure)
    lines += _tost_lines(stats)
    dtw_png = None
    if stats.get("dtw"):
        dtw_png = "fig_dtw.png"
        dtw_figure(out / dtw_png, stats["dtw"])
    lines += _dtw_lines(stats, dtw_png)
    lines += ["## Responses of the DD assistance (like Fig. 5)", ""]
    if not response_traces:
        lines += ["No response traces were given.", ""]
    used: set[str] = set()
    for name, trace in (response_traces or {}).items():
        slug = _slug(name)
        while slug in used:  # names differing only in punctuation or case keep their own files
            slug += "_"
        used.add(slug)
        figure = f"fig_response_{slug}.png"
        response_figure(out / figure, name, trace)
        lines += [f"![Fig. 5-style response: {name}]({figure})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
