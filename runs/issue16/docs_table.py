"""Writes the converged Table I's "Where the sweep stands" table in docs/training.md from
outputs/table1_converged/table.md (runs/issue16/table1_build.sh's): the result rows merged with the training table
beside them, each method's label saying how it was trained, intervals only where 2 or more seeds exist (one-seed
rows: the mean; their Wilson intervals stay in table.md). Replaces the table that follows the line starting with
"**Where the sweep stands" and updates that line's time. Run from the repository root:
    python runs/issue16/docs_table.py [--table outputs/table1_converged/table.md] [--docs docs/training.md]
"""
from __future__ import annotations

import argparse
import datetime
import re
from pathlib import Path

LABELS = {
    "orca": "orca (margin 0.25 m, the env's)",
    "orca_margin0": "orca_margin0 (CrowdNav's robot)",
    "cadrl": "cadrl (PPO)",
    "cadrl_value_mc_to": "cadrl (value: CrowdNav's procedure, MC targets, trained with 1 human)",
    "sarl": "sarl (PPO)",
    "sarl_value_mc_to": "sarl (value: CrowdNav's procedure, MC targets)",
    "rgl": "rgl (PPO, skip connections)",
    "rgl_value_td": "rgl (value: RGL's code's procedure, TD targets)",
    "navidiff": "navidiff (deployed: preference selection)",
    "navidiff_noselect": "navidiff_noselect (its networks alone, `eval.select=none`)",
}
HEADER = "| Method | SR 5 | SR 10 | SR 15 | SS 5 | SS 10 | SS 15 | seeds | trained with | training s |"


def tables(text: str) -> list[list[list[str]]]:
    """The markdown tables of ``text``, each a list of rows of cells (the separator row dropped)."""
    out, cur = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(set(c) <= {"-"} for c in cells):
                cur.append(cells)
        elif cur:
            out.append(cur)
            cur = []
    return out


def rows(table_md: str) -> list[str]:
    """The docs rows: Table I's cells (intervals dropped for one-seed rows) + seeds, training, wall-clock."""
    results, training = tables(table_md)[:2]
    info = {r[0]: r for r in training[1:]}
    out = []
    for r in results[1:]:
        name, cells = r[0], r[1:]
        _, trained, seeds, wall = info[name][:4]
        if seeds == "1":
            cells = [re.sub(r"\s*\[.*\]", "", c) for c in cells]
        if trained == "not trained":
            seeds = "–"
        if name.endswith(("_value_mc_to", "_value_td")):
            trained = "value, CrowdNav 10000 episodes"
        if "(its policy re-evaluated)" in trained:
            trained, wall = "navidiff's (its policy re-evaluated)", "–"
        out.append("| " + " | ".join([LABELS.get(name, name), *cells, seeds, trained, wall]) + " |")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--table", default="outputs/table1_converged/table.md")
    p.add_argument("--docs", default="docs/training.md")
    args = p.parse_args()
    docs = Path(args.docs).read_text().splitlines()
    start = next(i for i, line in enumerate(docs) if line.startswith("**Where the sweep stands"))
    head = next(i for i in range(start, len(docs)) if docs[i].startswith(HEADER))
    end = next(i for i in range(head, len(docs)) if not docs[i].startswith("|"))
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    docs[start] = re.sub(r"\(\d{4}-\d\d-\d\d \d\d:\d\d UTC", f"({now}", docs[start], count=1)
    new = rows(Path(args.table).read_text())
    docs[head + 2:end] = new
    Path(args.docs).write_text("\n".join(docs) + "\n")
    print(f"{args.docs}: {end - head - 2} rows replaced by {len(new)} from {args.table}")


if __name__ == "__main__":
    main()
