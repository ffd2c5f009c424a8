"""The paper's Table I beside navidiff's: ``recipes/table.py --paper FILE`` (docs/training.md § Table I).

`PAPER_TABLE1` holds the figures of the NaviDIFF paper's Table I (``../shared/docs/navidiff-paper.tex``,
``table:exp1``): success rate (%) and social score of each method at 5, 10 and 15 humans, 500 test
cases each, in the paper's own environment and training. `paper_markdown` puts them beside the
rows of a navidiff table; a variant row (``orca_margin0``, ``sarl_value_mc_to``, ``navidiff (pre-training)``)
is compared with its method's paper row.
"""
from __future__ import annotations

from typing import Any, Iterable

from navidiff.eval.report import merge_by_policy, table1_method

__all__ = ["PAPER_TABLE1", "paper_cell", "paper_markdown"]

# method -> metric -> {humans: value}; success in %, social score as printed (the paper's definition, from NaviSTAR)
PAPER_TABLE1: dict[str, dict[str, dict[int, float]]] = {
    name: {"success_rate": dict(zip((5, 10, 15), sr)), "social_score": dict(zip((5, 10, 15), ss))}
    for name, sr, ss in (
        ("orca", (24, 9, 2), (30, 13, 10)),
        ("social_force", (40, 22, 8), (35, 25, 14)),
        ("cadrl", (78, 70, 63), (60, 58, 55)),
        ("sarl", (84, 77, 65), (65, 61, 58)),
        ("rgl", (40, 36, 32), (34, 30, 25)),
        ("dsrnn", (90, 83, 77), (78, 75, 70)),
        ("navistar", (91, 90, 83), (85, 82, 85)),
        ("navistar_ph", (97, 85, 85), (88, 85, 83)),
        ("navistar_diff", (94, 88, 86), (91, 90, 84)),
        ("navidiff", (96, 92, 90), (94, 93, 90)),
    )
}
_SCALE = {"success_rate": 100.0, "social_score": 1.0}


def paper_cell(ours: float | None, paper: float | None) -> str:
    """``ours (paper; ours - paper)`` with one decimal, ``–`` for a missing side."""
    if ours is None:
        return "–" if paper is None else f"– ({paper:g})"
    if paper is None:
        return f"{ours:.1f}"
    return f"{ours:.1f} ({paper:g}; {ours - paper:+.1f})"


def paper_markdown(results: Iterable[dict[str, Any]]) -> str:
    """navidiff's rows (``metrics.json`` contents, seeds merged as in Table I) beside the paper's Table I.

    Returns a Markdown table, a cell per metric and human count: navidiff's mean over seeds, then in
    parentheses the paper's figure for the row's method and the difference.
    """
    merged = merge_by_policy(results)
    humans = sorted({int(h) for r in merged for h in r["settings"]} | {5, 10, 15})
    head = ["Method", "paper row"] + [f"{m} {h}" for m in ("SR", "SS") for h in humans]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in merged:
        method = table1_method(r["policy"])
        paper = PAPER_TABLE1.get(method or "", {})
        row = [r["policy"], method if paper else "–"]
        for metric in ("success_rate", "social_score"):
            for h in humans:
                s = r["settings"].get(str(h)) or {}
                ours = None if s.get(metric) is None else s[metric] * _SCALE[metric]
                row.append(paper_cell(ours, paper.get(metric, {}).get(h)))
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Each cell: navidiff (mean over seeds) (the paper's Table I for the row's method; the difference). "
              "The paper's figures come from its own environment, training and test cases; its social score is "
              "its own definition, navidiff's is navidiff-ss-v1 (docs/metrics.md), so an SS difference compares "
              "two scales, not two robots."]
    return "\n".join(lines) + "\n"
