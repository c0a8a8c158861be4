"""The paper's calibration findings (``../shared/paper/calibration.md``) held against a study's statistics.

calibration.md restates part of the paper's results (tracking error on and off the path, its Table 1;
power-based effort, its Table 4) as findings. Each is one of:

- ``A < B``: A's value is lower and the Holm-corrected Wilcoxon difference is significant;
- ``A = B``: no significant difference (corrected p >= 0.05);
- ``A ~ B``: equivalent by the study's TOST (``stats.json`` ``tost``; its margin rule, not the
  paper's, which calibration.md gives in units it does not state);
- ``A > size``: A's median off-path RMS error is larger than the obstacles' radius (people go around
  them: the tool's tip must leave the path by more than that to pass an obstacle on it).

``score(stats, task)`` says, finding by finding, what the emulation shows and whether it agrees;
``report.md`` prints it (``markdown_lines``). Direction is read from the Wilcoxon ``z`` of the pair
(``z > 0`` when the first condition tends to exceed the second, ``ddteleop/stats.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence


@dataclass(frozen=True)
class Finding:
    measure: str  # a stats.json measure
    a: str
    relation: str  # "<", "=", "~" or "> size"
    b: str = ""
    note: str = ""

    @property
    def text(self) -> str:
        if self.relation == "> size":
            return f"{self.a} > obstacle radius"
        return f"{self.a} {self.relation} {self.b}"


def _pairs(measure: str, relation: str, pairs: str) -> list[Finding]:
    """``"nP Na, Tk Na"`` -> two findings ``nP rel Na``, ``Tk rel Na``."""
    out = []
    for pair in pairs.split(","):
        a, b = pair.split()
        out.append(Finding(measure, a, relation, b))
    return out


ON, OFF, EFFORT = "rms_on_path_m", "rms_off_path_m", "map_effort_W"
FAMILIES = {ON: "tracking error on the path", OFF: "tracking error off the path", EFFORT: "power-based effort"}

FINDINGS: tuple[Finding, ...] = (
    # tracking error on the path
    *_pairs(ON, "<", "nP Na, Tk Na"), *_pairs(ON, "=", "In Na"),
    *_pairs(ON, "<", "nP Ha, Tk Ha"), *_pairs(ON, "=", "In Ha"), *_pairs(ON, "~", "In Ha"),
    *_pairs(ON, "<", "nP In, Tk In"),
    # off the path
    *_pairs(OFF, "<", "nP Na, Tk Na, In Na, Ha Na"),
    *_pairs(OFF, "<", "nP Ha, Tk Ha, In Ha"),
    *_pairs(OFF, "=", "nP Tk, In Tk"),
    *(Finding(OFF, c, "> size") for c in ("nP", "Tk", "In", "Ha", "Na")),
    # power-based effort
    *_pairs(EFFORT, "<", "In Tk"), *_pairs(EFFORT, "=", "nP In, nP Tk"),
    *_pairs(EFFORT, "=", "nP Ha, Tk Ha, In Ha"), *_pairs(EFFORT, "~", "Tk Ha"),
    *_pairs(EFFORT, "<", "Na nP, Na Tk, Na In, Na Ha"),
)


def _posthoc(measure: Mapping, a: str, b: str) -> tuple[dict | None, float]:
    """The post-hoc row of ``a`` against ``b`` and the sign that makes its ``z`` read as ``a - b``."""
    for row in measure.get("posthoc") or []:
        if (row["a"], row["b"]) == (a, b):
            return row, 1.0
        if (row["a"], row["b"]) == (b, a):
            return row, -1.0
    return None, 1.0


def _tost(measure: Mapping, a: str, b: str) -> dict | None:
    for row in measure.get("tost") or []:
        if {row["a"], row["b"]} == {a, b}:
            return row
    return None


def judge(finding: Finding, stats: Mapping, obstacle_radius_m: float) -> dict:
    """``{"finding", "family", "emulation", "reproduced"}`` for one finding (``reproduced`` None
    when the statistics do not hold what it needs)."""
    out = {"finding": finding.text, "family": FAMILIES[finding.measure], "emulation": "not in the statistics",
           "reproduced": None}
    measure = (stats.get("measures") or {}).get(finding.measure)
    if measure is None:
        return out
    if finding.relation == "> size":
        median = ((measure.get("descriptives") or {}).get(finding.a) or {}).get("median")
        if median is not None:
            out["emulation"] = f"median {median * 1e3:.1f} mm, radius {obstacle_radius_m * 1e3:.1f} mm"
            out["reproduced"] = median > obstacle_radius_m
        return out
    if finding.relation == "~":
        row = _tost(measure, finding.a, finding.b)
        if row is not None and row.get("p_holm") is not None:
            out["emulation"] = f"TOST p_holm {row['p_holm']:.3g} ({row.get('margin_rule', '')})"
            out["reproduced"] = bool(row.get("equivalent"))
        return out
    row, sign = _posthoc(measure, finding.a, finding.b)
    if row is None or row.get("p_holm") is None:
        return out
    z = (row.get("z") or 0.0) * sign
    significant = bool(row.get("significant"))
    shown = f"{finding.a} {'<' if z < 0 else '>'} {finding.b}" if significant else f"{finding.a} = {finding.b}"
    out["emulation"] = f"{shown} (p_holm {row['p_holm']:.3g})"
    out["reproduced"] = (significant and z < 0) if finding.relation == "<" else not significant
    return out


def score(stats: Mapping, obstacle_radius_m: float, findings: Sequence[Finding] = FINDINGS) -> dict:
    """Every finding judged, and how many the study reproduces of those it could judge."""
    rows = [judge(f, stats, obstacle_radius_m) for f in findings]
    judged = [r for r in rows if r["reproduced"] is not None]
    return {"findings": rows, "reproduced": sum(1 for r in judged if r["reproduced"]), "judged": len(judged),
            "total": len(rows)}


def markdown_lines(result: Mapping) -> list[str]:
    lines = ["## The paper's calibration findings against the emulation", "",
             f"{result['reproduced']} of {result['judged']} findings of `calibration.md` (tracking error, "
             f"effort) reproduced (of {result['total']}; direction and significance by Wilcoxon-Holm, "
             "equivalence by the study's TOST). The held-back families are not scored here.", "",
             "| family | the paper | the emulation | agrees |", "|---|---|---|---|"]
    for r in result["findings"]:
        agrees = {True: "yes", False: "**no**", None: "-"}[r["reproduced"]]
        lines.append(f"| {r['family']} | {r['finding']} | {r['emulation']} | {agrees} |")
    return lines + [""]
