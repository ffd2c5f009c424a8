"""Issue 14's acceptance targets per run from Table P grids (preferences.json): success at the default preference,
the min-gap difference between d* 0.6 and 0.2 (no side), speed error at each speed fraction, side compliance for
side -1 / +1 at each distance. The same columns as table_p.md (speed error of successful episodes, pooled side share).

    python runs/issue14/targets.py runs/issue14/table_p_now/navidiff/seed*  [--humans 10]
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def point(points: list[dict], d: float, side: int, f: float) -> dict:
    for p in points:
        if abs(p["social_distance"] - d) < 1e-9 and p["passing_side"] == side and abs(p["speed_fraction"] - f) < 1e-9:
            return p
    raise KeyError(f"no grid point d*={d} side={side} f*={f}")


def fmt(s: dict, key: str, scale: float = 1.0, digits: int = 2) -> str:
    lo, hi = s[f"{key}_ci"]
    return f"{scale * s[key]:.{digits}f} [{scale * lo:.{digits}f}, {scale * hi:.{digits}f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="folders holding a Table P preferences.json")
    ap.add_argument("--humans", default="10")
    args = ap.parse_args()
    print("| run | SR % at the default | min gap d* 0.2 / 0.6 m (no side) | difference | speed error f* 0.6 / 0.8 / 1.0 "
          "| on side -1 / +1 % at d* 0.2, 0.4, 0.6 |")
    print("|---|---|---|---|---|---|")
    for run in args.runs:
        data = json.loads((Path(run) / "preferences.json").read_text())
        pts, h = data["points"], args.humans
        get = lambda d, side, f: point(pts, d, side, f)["settings"][h]  # noqa: E731
        default = get(0.25, 0, 1.0)
        near, far = get(0.2, 0, 1.0), get(0.6, 0, 1.0)
        apart = far["min_human_gap_ci"][0] > near["min_human_gap_ci"][1]
        diff = far["min_human_gap"] - near["min_human_gap"]
        speed = " / ".join(f"{get(0.25, 0, f)['speed_error_success']:.2f}" for f in (0.6, 0.8, 1.0))
        side = ", ".join(f"{100 * get(d, -1, 1.0)['side_compliance_pooled']:.1f} / "
                         f"{100 * get(d, 1, 1.0)['side_compliance_pooled']:.1f}" for d in (0.2, 0.4, 0.6))
        print(f"| {data['policy']} {run} | {fmt(default, 'success_rate', 100, 1)} | {near['min_human_gap']:.2f} / "
              f"{far['min_human_gap']:.2f} | {diff:+.2f}{' (apart)' if apart else ' (overlap)'} | {speed} | {side} |")


if __name__ == "__main__":
    main()
