"""Tables of evaluation results: the paper's Table I layout from metrics.json files."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterable


def _cell(summary: dict[str, Any] | None, name: str, scale: float) -> str:
    if summary is None or summary.get(name) is None:
        return "–"
    value = summary[name] * scale
    ci = summary.get(f"{name}_ci")
    if ci and ci[0] is not None and ci[1] is not None:
        return f"{value:.1f} [{ci[0] * scale:.1f}, {ci[1] * scale:.1f}]"
    return f"{value:.1f}"


def merge_by_policy(results: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """One result per policy, first-seen order: runs of the same policy (e.g. a multirun over
    ``env.num_humans``) have their settings merged; a later run overrides a repeated setting."""
    merged: dict[str, dict[str, Any]] = {}
    for r in results:
        m = merged.setdefault(r["policy"], {**r, "settings": {}})
        m["settings"].update(r["settings"])
    return list(merged.values())


def table_markdown(results: Iterable[dict[str, Any]]) -> str:
    """Table I: one row per method, success rate (%) and social score at each human count.

    Args:
        results: ``metrics.json`` contents as written by :func:`navidiff.eval.evaluate.evaluate`;
            runs of one policy are merged (:func:`merge_by_policy`).

    Returns:
        A Markdown table; each cell is ``value [95 % interval]``, ``–`` where a setting is missing.
    """
    results = merge_by_policy(results)
    humans = sorted({int(h) for r in results for h in r["settings"]})
    versions = sorted({r.get("social_score_version", "?") for r in results})
    head = ["Method"] + [f"SR {h}" for h in humans] + [f"SS {h}" for h in humans]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        s = r["settings"]
        row = [r["policy"]]
        row += [_cell(s.get(str(h)), "success_rate", 100.0) for h in humans]
        row += [_cell(s.get(str(h)), "social_score", 1.0) for h in humans]
        lines.append("| " + " | ".join(row) + " |")
    episodes = sorted({r.get("episodes_per_setting") for r in results})
    lines.append("")
    lines.append(f"SR: success rate in %, SS: social score ({', '.join(versions)}), 95 % intervals "
                 f"(Wilson for SR, bootstrap for SS); {'/'.join(map(str, episodes))} test episodes per setting.")
    return "\n".join(lines) + "\n"


def load_results(paths: Iterable[str | Path]) -> list[dict[str, Any]]:
    """Read metrics.json files (a run folder or the file itself); a missing one raises naming it."""
    out = []
    for p in paths:
        p = Path(p)
        f = p / "metrics.json" if p.is_dir() else p
        if not f.exists():
            raise FileNotFoundError(f"no metrics.json at {f}")
        out.append(json.loads(f.read_text()))
    return out
