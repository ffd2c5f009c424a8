"""Merge evaluation runs into the paper's Table I.

    python recipes/table.py RUN_DIR [RUN_DIR ...] [--out table.md] [--chart chart.png]

Each argument is a run folder holding metrics.json (or the file itself); one row per run.
``--chart`` also draws the outcome rates and social score of every run and setting (Fig. 3).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from navidiff.eval.render import bar_chart
from navidiff.eval.report import load_results, table_markdown


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="run folders or metrics.json files")
    p.add_argument("--out", type=Path, default=None, help="also write the table to this file")
    p.add_argument("--chart", type=Path, default=None, help="also write a bar chart PNG here")
    a = p.parse_args(argv)
    results = load_results(a.runs)
    table = table_markdown(results)
    print(table)
    if a.out is not None:
        a.out.write_text(table)
    if a.chart is not None:
        bars = {f"{r['policy']} ({h})": s for r in results for h, s in r["settings"].items()}
        print(f"chart: {bar_chart(bars, a.chart, title='outcomes per policy and human count')}")


if __name__ == "__main__":
    main()
