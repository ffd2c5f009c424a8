"""Merge evaluation runs into the paper's Table I.

    python recipes/table.py RUN_DIR [RUN_DIR ...] [--out table.md] [--chart fig3.png [--chart-humans 10]] [--partial]
    python recipes/table.py outputs/table1/*/seed* --out outputs/table1/table.md --chart outputs/table1/fig3.png

Each argument is a run folder holding metrics.json (or the file itself). Runs of one policy (seeds,
human counts) merge into one row, in Table I's order; a second table says how each method was
trained (read from the run folders' train.csv and config.yaml) and its wall-clock. ``--chart``
draws Fig. 3 for one human count: success / collision / timeout rate and social score per method.
``--chart`` also draws the outcome rates and social score of every run and setting (Fig. 3).
``--table-p FILE`` (and ``--figure-p FILE``) merge the runs' preferences.json (``eval.preferences=grid``)
into Table P, method x preference -> compliance and success (navidiff.eval.preferences), and its figure.

    python recipes/table.py outputs/tableP/* --table-p outputs/tableP/table_p.md --figure-p outputs/tableP/table_p.png

``--paper FILE`` also writes the rows beside the paper's Table I (navidiff.eval.paper): each cell navidiff's
figure, the paper's for the row's method and their difference.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from navidiff.eval.paper import paper_markdown
from navidiff.eval.preferences import plot_table_p, table_p_markdown
from navidiff.eval.render import bar_chart
from navidiff.eval.report import load_results, merge_by_policy, table_markdown


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="run folders or metrics.json files")
    p.add_argument("--out", type=Path, default=None, help="also write the table to this file")
    p.add_argument("--chart", type=Path, default=None, help="also write Fig. 3 (a bar chart PNG) here")
    p.add_argument("--chart-humans", type=int, default=10,
                   help="the human count Fig. 3 shows (default 10, the training setting)")
    p.add_argument("--partial", action="store_true", help="skip run folders without metrics.json (still running)")
    p.add_argument("--paper", type=Path, default=None, help="also write the rows beside the paper's Table I here")
    p.add_argument("--table-p", type=Path, default=None, help="also write Table P (from preferences.json) here")
    p.add_argument("--figure-p", type=Path, default=None, help="also draw Table P's figure (a PNG) here")
    p.add_argument("--p-humans", type=int, default=None, help="the human count of Table P (default: the runs' first)")
    a = p.parse_args(argv)
    if a.table_p is not None or a.figure_p is not None:
        table_p(a)
    results = load_results(a.runs, partial=a.partial)
    skipped = len(a.runs) - len(results)
    if skipped:
        print(f"skipped {skipped} run folder(s) without metrics.json", file=sys.stderr)
    table = table_markdown(results)
    print(table)
    if a.out is not None:
        a.out.write_text(table)
    if a.paper is not None:
        a.paper.parent.mkdir(parents=True, exist_ok=True)
        a.paper.write_text(paper_markdown(results))
        print(f"beside the paper: {a.paper}")
    if a.chart is not None:
        h = str(a.chart_humans)
        merged = merge_by_policy(results)
        bars = {r["policy"]: r["settings"][h] for r in merged if h in r["settings"]}
        if not bars:
            have = sorted({int(k) for r in merged for k in r["settings"]})
            raise SystemExit(f"--chart-humans={a.chart_humans}: no run has that setting; they have {have}")
        title = f"outcomes and social score, {h} humans (mean over seeds, 95 % interval)"
        print(f"chart: {bar_chart(bars, a.chart, title=title)}")


def table_p(a: argparse.Namespace) -> None:
    """Table P and its figure from the runs' preferences.json."""
    files = [Path(r) / "preferences.json" if Path(r).is_dir() else Path(r) for r in a.runs]
    missing = [str(f) for f in files if not f.exists()]
    if missing and not a.partial:
        raise SystemExit(f"--table-p: no preferences.json at {', '.join(missing)} (evaluate with eval.preferences=grid)")
    results = []
    for f in files:
        if f.exists():
            result = json.loads(f.read_text())
            if f.parent.name == "pretrain":  # a pipeline's PPO stage is a row of its own, as in Table I
                result["policy"] = f"{result['policy']} (pre-training)"
            results.append(result)
    text = table_p_markdown(results, a.p_humans)
    print(text)
    if a.table_p is not None:
        a.table_p.parent.mkdir(parents=True, exist_ok=True)
        a.table_p.write_text(text)
    if a.figure_p is not None:
        print(f"figure: {plot_table_p(results, a.figure_p, a.p_humans)}")


if __name__ == "__main__":
    main()
