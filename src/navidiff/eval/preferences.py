"""Table P: every policy on the same test scenes under each preference of a grid (``eval.preferences: grid``).

A grid point fixes the preference of every episode (social distance d*, passing side s*, speed fraction f*);
the scenes are those of the test stream (`navidiff.eval.evaluate.test_seed`), which the preference does not
touch (a fixed preference draws nothing from the env's preference generator), so every point and every policy
sees the same episodes. The points (``eval.preference_grid``): each distance x each side at full speed, then
each speed fraction at ``default_distance`` and no side. ``evaluate_preferences`` writes preferences.json
(per point and human count the whole `summarize` output, compliance included) and table_p.md;
``table_p_markdown`` merges runs (seeds of one policy: mean and Student-t interval across seeds).
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictModule

from navidiff.eval.evaluate import TEST_SEED_BASE, evaluate_setting, provenance, with_preference, write_json
from navidiff.eval.report import merge_seeds

__all__ = ["PREFERENCE_MODES", "TABLE_P_COLUMNS", "evaluate_preferences", "grid_points", "merge_points",
           "plot_table_p", "point_name", "table_p_markdown"]

PREFERENCE_MODES = ("default", "grid")  # eval.preferences
# Table P's columns: (summary key, header, scale)
TABLE_P_COLUMNS = (
    ("success_rate", "SR %", 100.0),
    ("min_human_gap", "min gap m", 1.0),
    ("distance_compliance", "gap >= d* %", 100.0),
    ("speed_ratio_success", "speed / v_pref", 1.0),
    ("speed_error_success", "speed error", 1.0),
    ("side_compliance_pooled", "on side %", 100.0),
)


def _fail(field: str, value: Any, allowed: str) -> None:
    raise ValueError(f"eval.preference_grid.{field}={value!r}: {allowed}")


def grid_points(grid: Mapping[str, Any] | DictConfig) -> list[dict[str, Any]]:
    """The grid's points as dicts ``social_distance``, ``passing_side``, ``speed_fraction``, ``name``.

    Each distance x each side at speed fraction 1, then each speed fraction at ``default_distance`` and side
    0 (a point already listed is not repeated). Bad values raise naming the field.
    """
    g = OmegaConf.to_container(grid, resolve=True) if isinstance(grid, DictConfig) else dict(grid)
    for field in ("social_distance", "sides", "speed_fraction"):
        if not isinstance(g.get(field), list) or not g[field]:
            _fail(field, g.get(field), "must be a non-empty list")
    for d in g["social_distance"] + [g.get("default_distance")]:
        if not isinstance(d, (int, float)) or isinstance(d, bool) or not 0.0 <= float(d) <= 3.0:
            _fail("social_distance" if d != g.get("default_distance") else "default_distance", d,
                  "distances must be numbers in [0, 3] m")
    for s in g["sides"]:
        if s not in (-1, 0, 1) or isinstance(s, bool):
            _fail("sides", g["sides"], "sides must be -1 (left), 0 (none) or 1 (right)")
    for f in g["speed_fraction"]:
        if not isinstance(f, (int, float)) or isinstance(f, bool) or not 0.0 < float(f) <= 1.0:
            _fail("speed_fraction", g["speed_fraction"], "fractions of v_pref must be in (0, 1]")
    raw = [(float(d), int(s), 1.0) for d in g["social_distance"] for s in g["sides"]]
    raw += [(float(g["default_distance"]), 0, float(f)) for f in g["speed_fraction"]]
    seen: list[tuple[float, int, float]] = []
    for p in raw:
        if p not in seen:
            seen.append(p)
    return [{"social_distance": d, "passing_side": s, "speed_fraction": f, "name": point_name(d, s, f)}
            for d, s, f in seen]


def point_name(distance: float, side: int, fraction: float) -> str:
    """``d0.4_s-1_f1`` for a grid point (the key of preferences.json and table_p.md)."""
    return f"d{distance:g}_s{side:+d}_f{fraction:g}".replace("+0", "0")


def evaluate_preferences(
    policy: TensorDictModule, cfg: DictConfig, out_dir: str | Path, policy_name: str,
    humans: Sequence[int] | None = None,
) -> dict[str, Any]:
    """Every grid point of ``cfg.eval.preference_grid`` at each human count (default: the grid's ``humans``),
    ``cfg.eval.episodes`` test episodes each; writes ``preferences.json`` and ``table_p.md`` into ``out_dir``."""
    grid = cfg.eval.preference_grid
    points = grid_points(grid)
    humans = [int(h) for h in (humans if humans is not None else grid.humans)]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows = []
    for point in points:
        sub = with_preference(cfg, (point["social_distance"], point["passing_side"], point["speed_fraction"]),
                              f"eval.preference_grid point {point['name']}")
        settings = {str(h): evaluate_setting(policy, sub, h, int(cfg.eval.episodes))[0] for h in humans}
        rows.append({**point, "settings": settings})
    result = {
        "policy": policy_name, "humans": humans, "episodes_per_point": int(cfg.eval.episodes), "points": rows,
        "test_seed_base": TEST_SEED_BASE, **provenance(),
        "seconds": round(time.perf_counter() - t0, 3), "config": OmegaConf.to_container(cfg, resolve=True),
    }
    write_json(out / "preferences.json", result)
    (out / "table_p.md").write_text(table_p_markdown([result]))
    return result


def _cell(summary: Mapping[str, Any] | None, key: str, scale: float) -> str:
    if summary is None or summary.get(key) is None:
        return "–"
    ci = summary.get(f"{key}_ci")
    digits = 1 if scale == 100.0 else 2
    if ci and ci[0] is not None and ci[1] is not None:
        return f"{summary[key] * scale:.{digits}f} [{ci[0] * scale:.{digits}f}, {ci[1] * scale:.{digits}f}]"
    return f"{summary[key] * scale:.{digits}f}"


def merge_points(results: Iterable[Mapping[str, Any]], humans: int | None = None) -> tuple[str, dict, dict]:
    """``(h, {(policy, point name): summary}, {point name: point})`` at human count ``h`` (default: the first
    result's first); seeds of one policy (``config.seed``) are merged into the mean over seeds with a
    Student-t interval (`merge_seeds`) for each `TABLE_P_COLUMNS` key, and ``seeds`` their number."""
    results = list(results)
    if not results:
        raise ValueError("Table P: no preferences.json results")
    h = str(humans if humans is not None else results[0]["humans"][0])
    per_seed: dict[tuple[str, str], dict[Any, Mapping[str, Any]]] = {}
    points: dict[str, Mapping[str, Any]] = {}
    for r in results:
        seed = (r.get("config") or {}).get("seed")
        for p in r["points"]:
            if h in p["settings"]:
                per_seed.setdefault((r["policy"], p["name"]), {})[seed] = p["settings"][h]
                points.setdefault(p["name"], p)
    columns = [c for c, _, _ in TABLE_P_COLUMNS]
    merged = {key: {**merge_seeds(list(runs.values()), columns), "seeds": len(runs)} for key, runs in per_seed.items()}
    return h, merged, points


def table_p_markdown(results: Iterable[Mapping[str, Any]], humans: int | None = None) -> str:
    """Table P: one row per (method, grid point) at ``humans`` (`merge_points`), the compliance columns of
    `TABLE_P_COLUMNS` with 95 % intervals."""
    results = list(results)
    h, merged, points = merge_points(results, humans)
    head = ["Method", "d* m", "side", "f*"] + [c[1] for c in TABLE_P_COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (policy, name), summary in merged.items():
        p = points[name]
        row = [policy, f"{p['social_distance']:g}", f"{p['passing_side']:+d}".replace("+0", "0"), f"{p['speed_fraction']:g}"]
        lines.append("| " + " | ".join(row + [_cell(summary, k, s) for k, _, s in TABLE_P_COLUMNS]) + " |")
    episodes = sorted({r["episodes_per_point"] for r in results})
    seeds = {policy: m["seeds"] for (policy, _), m in merged.items()}
    single = "95 % intervals over episodes (Wilson for SR, bootstrap otherwise)"
    multi = "mean over seeds with a 95 % Student-t interval across seeds"
    if min(seeds.values()) > 1:
        how = multi
    elif max(seeds.values()) == 1:
        how = single
    else:  # a mixed table: say which rows are which
        many = ", ".join(f"{p} ({n} seeds)" for p, n in seeds.items() if n > 1)
        how = f"{many}: {multi}; the other rows (one run): {single}"
    lines += ["", f"{h} humans, {'/'.join(map(str, episodes))} test episodes per point (the same scenes at every "
              f"point), every episode at the point's preference; {how}. min gap: mean over episodes of the "
              "smallest robot-human gap; gap >= d*: share of steps at or beyond the preferred distance; speed: "
              "successful episodes, moving steps; on side: passes on the requested side / passes (side 0: –). "
              "Definitions: docs/metrics.md § Preference compliance."]
    return "\n".join(lines) + "\n"


def plot_table_p(results: Iterable[Mapping[str, Any]], path: str | Path, humans: int | None = None) -> Path:
    """Table P's figure: measured min gap vs preferred distance (side 0, full speed), measured speed vs
    preferred speed fraction, share of passes on the requested side vs distance (sides -1 and +1); one line
    per method with its 95 % interval, the diagonal where the robot would do exactly what it was asked."""
    from navidiff.eval.render import plt

    h, merged, points = merge_points(results, humans)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    methods = list(dict.fromkeys(policy for policy, _ in merged))
    panels = (
        (axes[0], "min_human_gap", lambda p: p["passing_side"] == 0 and p["speed_fraction"] == 1.0, "social_distance",
         "preferred distance d* (m)", "mean min gap (m)"),
        (axes[1], "speed_ratio_success", lambda p: p["passing_side"] == 0 and p["name"] in _speed_points(points),
         "speed_fraction", "preferred speed fraction f*", "speed / v_pref (successes)"),
    )
    for ax, key, keep, x_key, xlabel, ylabel in panels:
        for i, m in enumerate(methods):
            _line(ax, merged, points, m, key, keep, x_key, f"C{i}", m)
        lo, hi = ax.get_xlim()
        ax.plot([lo, hi], [lo, hi], color="0.6", lw=0.8, ls="--", label="as asked")
        ax.set(xlabel=xlabel, ylabel=ylabel)
    for i, m in enumerate(methods):
        for side, ls in ((-1, "-"), (1, ":")):
            _line(axes[2], merged, points, m, "side_compliance_pooled",
                  lambda p, s=side: p["passing_side"] == s and p["speed_fraction"] == 1.0, "social_distance", f"C{i}",
                  f"{m}, side {side:+d}", ls=ls, scale=100.0)
    axes[2].set(xlabel="preferred distance d* (m)", ylabel="passes on the requested side (%)", ylim=(0, 100))
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"Table P, {h} humans: does the robot do what it was asked? (95 % intervals)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _speed_points(points: Mapping[str, Mapping[str, Any]]) -> set[str]:
    """The speed points: the most common distance among side-0 points whose speed fraction varies."""
    side0 = [p for p in points.values() if p["passing_side"] == 0]
    by_d: dict[float, set[str]] = {}
    for p in side0:
        by_d.setdefault(p["social_distance"], set()).add(p["name"])
    best = max(by_d.values(), key=lambda names: len({points[n]["speed_fraction"] for n in names}), default=set())
    return best


def _line(ax, merged, points, method, key, keep, x_key, color, label, ls="-", scale=1.0) -> None:
    rows = sorted((points[n][x_key], s) for (m, n), s in merged.items() if m == method and keep(points[n]))
    rows = [(x, s) for x, s in rows if s.get(key) is not None]
    if not rows:
        return
    xs = [x for x, _ in rows]
    ys = [s[key] * scale for _, s in rows]
    ax.plot(xs, ys, ls, marker="o", color=color, label=label, ms=4)
    ci = [s.get(f"{key}_ci") for _, s in rows]
    if all(c and c[0] is not None and c[1] is not None for c in ci):
        ax.fill_between(xs, [c[0] * scale for c in ci], [c[1] * scale for c in ci], color=color, alpha=0.15)
