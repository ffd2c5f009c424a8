"""The paper's Table I beside navidiff's rows (navidiff.eval.paper, recipes/table.py --paper)."""
from __future__ import annotations

import json
import re
import subprocess
import sys

from conftest import REPO_ROOT
from navidiff.eval.paper import PAPER_TABLE1, paper_markdown

_TEX_NAMES = {"ORCA": "orca", "SF": "social_force", "CADRL": "cadrl", "SARL": "sarl", "RGL": "rgl", "DSRNN": "dsrnn",
              "NaviSTAR": "navistar", "NaviSTAR+PH": "navistar_ph", "NaviSTAR+Diff": "navistar_diff",
              "NaviDIFF": "navidiff"}


def test_the_figures_are_the_papers_table() -> None:
    """Every row of table:exp1 in the paper's TeX source, read here, equals PAPER_TABLE1."""
    tex = (REPO_ROOT.parent / "shared" / "docs" / "navidiff-paper.tex").read_text()
    body = tex[tex.index(r"\midrule", tex.index("Social Score")):tex.index(r"\bottomrule")]
    rows = {}
    for line in body.splitlines()[1:]:
        cells = [c.strip() for c in line.rstrip("\\ ").split("&")]
        name = re.sub(r"\\cite\{[^}]*\}", "", cells[0]).strip()
        numbers = [int(n) for c in cells[1:] if c for n in re.findall(r"\d+", c)]
        rows[_TEX_NAMES[name]] = numbers
    assert len(rows) == 10
    for method, numbers in rows.items():
        table = PAPER_TABLE1[method]
        assert numbers == [table["success_rate"][h] for h in (5, 10, 15)] + [table["social_score"][h] for h in (5, 10, 15)]


def _result(policy: str, seed: int, settings: dict[str, tuple[float, float]]) -> dict:
    return {"policy": policy, "config": {"seed": seed}, "episodes_per_setting": 500,
            "settings": {h: {"success_rate": sr, "social_score": ss} for h, (sr, ss) in settings.items()}}


def test_rows_sit_beside_their_methods_paper_row(tmp_path) -> None:
    results = [_result("sarl", 0, {"5": (0.90, 70.0), "10": (0.80, 60.0)}),
               _result("sarl", 1, {"5": (0.80, 66.0), "10": (0.70, 50.0)}),
               _result("orca_margin0", 0, {"10": (0.422, 31.0)}),
               _result("mine", 0, {"10": (0.5, 40.0)})]
    lines = paper_markdown(results).splitlines()
    assert lines[0] == "| Method | paper row | SR 5 | SR 10 | SR 15 | SS 5 | SS 10 | SS 15 |"
    rows = {line.split(" | ")[0][2:]: line.split(" | ")[1:] for line in lines[2:5]}
    # sarl: the mean over the two seeds beside SARL's 84 / 77 / 65 and 65 / 61 / 58; 15 humans not run here
    assert rows["sarl"] == ["sarl", "85.0 (84; +1.0)", "75.0 (77; -2.0)", "– (65)", "68.0 (65; +3.0)", "55.0 (61; -6.0)",
                            "– (58) |"]
    # a variant of a method is compared with its method's row: ORCA's 9 % at 10 humans
    assert rows["orca_margin0"][:3] == ["orca", "– (24)", "42.2 (9; +33.2)"]
    assert rows["mine"] == ["–", "–", "50.0", "–", "–", "40.0", "– |"]
    assert [line.split(" | ")[0] for line in lines[2:5]] == ["| orca_margin0", "| sarl", "| mine"]  # Table I's order
    # the recipe writes the same table
    for i, r in enumerate(results):
        run = tmp_path / f"run{i}"
        run.mkdir()
        (run / "metrics.json").write_text(json.dumps(r))
    out = tmp_path / "paper" / "table_paper.md"
    subprocess.run([sys.executable, "recipes/table.py", *(str(tmp_path / f"run{i}") for i in range(4)), "--paper",
                    str(out)], cwd=REPO_ROOT, check=True, capture_output=True, text=True)
    assert out.read_text() == paper_markdown(results)
