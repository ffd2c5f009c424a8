"""Tables of evaluation results: the paper's Table I layout from metrics.json files."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, Iterable

import yaml

# two-sided 95 % Student-t quantiles t_{0.975, n-1} for n = 2 .. 10 seeds (more: the normal 1.96)
_RANGE = {"success_rate": (0.0, 1.0), "collision_rate": (0.0, 1.0), "timeout_rate": (0.0, 1.0),
          "social_score": (0.0, 100.0), "navigation_time": (0.0, math.inf),
          "distance_compliance": (0.0, 1.0), "side_compliance_pooled": (0.0, 1.0), "speed_ratio_success": (0.0, math.inf),
          "speed_error_success": (0.0, math.inf)}
# Table I's row order (the sweep's methods); their variants follow each, other policies come last in first-seen order
TABLE1_ORDER = ("orca", "social_force", "cadrl", "sarl", "rgl", "dsrnn", "navistar", "navistar_ph", "navistar_diff",
                "navidiff")
_T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}


def _cell(summary: dict[str, Any] | None, name: str, scale: float) -> str:
    if summary is None or summary.get(name) is None:
        return "–"
    value = summary[name] * scale
    ci = summary.get(f"{name}_ci")
    if ci and ci[0] is not None and ci[1] is not None:
        return f"{value:.1f} [{ci[0] * scale:.1f}, {ci[1] * scale:.1f}]"
    return f"{value:.1f}"


def _seed(result: dict[str, Any]) -> Any:
    return (result.get("config") or {}).get("seed")


def over_seeds(summaries: list[dict[str, Any]], name: str) -> dict[str, Any]:
    """Mean over seeds of a per-seed metric with a 95 % Student-t interval across seeds (n >= 2)."""
    values = [s[name] for s in summaries if s.get(name) is not None]
    if not values:
        return {name: None}
    n, mean = len(values), sum(values) / len(values)
    if n < 2:
        return {name: mean, f"{name}_ci": None, "seeds": n}
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = _T975.get(n - 1, 1.96) * sd / math.sqrt(n)
    lo, hi = _RANGE.get(name, (-math.inf, math.inf))  # clipped to the metric's range
    return {name: mean, f"{name}_ci": [max(lo, mean - half), min(hi, mean + half)], "seeds": n}


TABLE1_METRICS = ("success_rate", "social_score", "collision_rate", "timeout_rate", "navigation_time")


def merge_seeds(runs: list[dict[str, Any]], names: Iterable[str]) -> dict[str, Any]:
    """One summary from the summaries of several seeds: the run itself for one seed, else for each of ``names``
    the mean over seeds with its Student-t interval (`over_seeds`)."""
    if len(runs) == 1:
        return runs[0]
    return {k: v for name in names for k, v in over_seeds(runs, name).items()}


def merge_by_policy(results: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """One result per policy, first-seen order.

    Runs of the same policy are merged: different human counts (a multirun over
    ``env.num_humans``) fill different settings; different seeds (``config.seed``) of one setting
    are kept side by side in ``seeds[setting]`` (a later run of the same seed overrides), and
    ``settings[setting]`` becomes their mean with a Student-t interval across seeds.
    """
    merged: dict[str, dict[str, Any]] = {}
    for r in results:
        m = merged.setdefault(r["policy"], {**r, "settings": {}, "seeds": {}, "budgets": {}})
        for h, summary in r["settings"].items():
            m["seeds"].setdefault(h, {})[_seed(r)] = summary
        if r.get("budget") is not None:
            m["budgets"][_seed(r)] = r["budget"]
    for m in merged.values():
        for h, per_seed in m["seeds"].items():
            m["settings"][h] = merge_seeds(list(per_seed.values()), TABLE1_METRICS)
    return sorted(merged.values(), key=lambda m: table1_rank(m["policy"]))  # stable: others keep their order


def table1_method(policy: str) -> str | None:
    """The method of `TABLE1_ORDER` a row is, or is a variant of (``<method>_...`` or ``<method> (...)``, e.g.
    ``orca_margin0``, ``sarl_value_mc_to``, ``navidiff (pre-training)``: the longest such name); None for another."""
    if policy in TABLE1_ORDER:
        return policy
    bases = [name for name in TABLE1_ORDER if policy.startswith((f"{name}_", f"{name} ("))]
    return max(bases, key=len) if bases else None


def table1_rank(policy: str) -> float:
    """A row's place in Table I: a method of `TABLE1_ORDER` at its index; a variant of one (`table1_method`)
    right after its method; any other policy after all of them."""
    method = table1_method(policy)
    if method is None:
        return float(len(TABLE1_ORDER))
    return TABLE1_ORDER.index(method) + (0.0 if method == policy else 0.5)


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
    seeds = sorted({len(v) for r in results for v in r.get("seeds", {}).values()})
    lines.append("")
    if seeds and max(seeds) > 1:
        lines.append(f"SR: success rate in %, SS: social score ({', '.join(versions)}); mean over "
                     f"{'/'.join(map(str, seeds))} seeds with a 95 % Student-t interval across seeds (rows with one "
                     f"seed: Wilson / bootstrap over episodes); {'/'.join(map(str, episodes))} test episodes per "
                     "setting and seed.")
    else:
        lines.append(f"SR: success rate in %, SS: social score ({', '.join(versions)}), 95 % intervals "
                     f"(Wilson for SR, bootstrap for SS); {'/'.join(map(str, episodes))} test episodes per setting.")
    prefs = {json.dumps(r.get("test_preference")) for r in results}
    if prefs == {"null"}:
        lines.append("Each episode at its env's own preference draw (eval.test_preference: null).")
    elif len(prefs) == 1:
        d, side, f = results[0]["test_preference"]
        side_txt = {-1: "-1 (left)", 0: "0 (none)", 1: "+1 (right)"}.get(int(side), f"{side:g}")
        lines.append(f"Every row tested at the same preference: social distance {d:g} m, passing side {side_txt}, "
                     f"speed fraction {f:g} (eval.test_preference; NaviDIFF trains with per-episode preferences).")
    else:
        shown = ", ".join(f"{r['policy']}: {r.get('test_preference')}" for r in results)
        lines.append(f"**The rows were tested at different preferences** ({shown}): not identical conditions.")
    if any(r["budgets"] for r in results):
        lines += ["", *budget_markdown(results)]
    return "\n".join(lines) + "\n"


_ALGO = {"ppo": "PPO", "sac": "SAC", "rlhf": "RLHF + SAC", "rlhf_ppo": "RLHF + PPO"}


def train_log(folder: str | Path) -> list[dict[str, str]]:
    """The rows of ``<folder>/train.csv`` (docs/training.md, *Logged columns*); [] when it is missing or empty."""
    log = Path(folder) / "train.csv"
    if not log.exists():
        return []
    with log.open() as f:
        return list(csv.DictReader(f))


def _stage(folder: Path) -> dict[str, Any] | None:
    """One training stage of a run folder: its algorithm, frames and wall-clock from train.csv and config.yaml."""
    rows, conf = train_log(folder), folder / "config.yaml"
    if not rows:
        return None
    algo = ((yaml.safe_load(conf.read_text()) or {}).get("algo") or {}).get("name") if conf.exists() else None
    return {"algo": _ALGO.get(algo, algo or "?"), "frames": int(float(rows[-1]["frames"])),
            "seconds": float(rows[-1]["wall_seconds"])}


def run_budget(run_dir: str | Path, result: dict[str, Any]) -> dict[str, Any]:
    """How a run's policy was obtained and what it cost: stages, training and test wall-clock seconds.

    The training stages are the run folder's ``pretrain/`` (when present) then the folder itself, each
    read from its ``train.csv`` (last ``frames`` and ``wall_seconds``) and ``config.yaml`` (``algo.name``);
    A folder without ``train.csv`` holds a policy that was evaluated without training, unless its ``config.yaml``
    names a ``checkpoint`` whose folder was trained (``recipes/evaluate.py checkpoint=...``, e.g. NaviDIFF's
    networks alone): then that folder's stages, marked ``(its policy re-evaluated)``.
    """
    run_dir = Path(run_dir)
    stages = [s for s in (_stage(run_dir / "pretrain"), _stage(run_dir)) if s is not None]
    label = " → ".join(f"{s['algo']} {s['frames'] / 1000:g}k" for s in stages) or "not trained"
    conf = run_dir / "config.yaml"
    ckpt = (yaml.safe_load(conf.read_text()) or {}).get("checkpoint") if not stages and conf.exists() else None
    if ckpt and Path(ckpt).parent.is_dir() and Path(ckpt).parent.resolve() != run_dir.resolve():
        trained = run_budget(Path(ckpt).parent, {})
        if trained["label"] != "not trained":
            return {"label": f"{trained['label']} (its policy re-evaluated)", "train_seconds": trained["train_seconds"],
                    "test_seconds": float(result.get("seconds") or 0.0)}
    return {"label": label, "train_seconds": sum(s["seconds"] for s in stages),
            "test_seconds": float(result.get("seconds") or 0.0)}


def budget_markdown(results: list[dict[str, Any]]) -> list[str]:
    """The training table beside Table I: how each method was trained and its wall-clock over seeds."""
    lines = ["| Method | Trained with (frames) | Seeds | Training s, mean [min, max] | Test s, mean |",
             "|---|---|---|---|---|"]
    for r in results:
        b = list(r["budgets"].values())
        if not b:
            continue
        labels = " / ".join(sorted({x["label"] for x in b}))
        train = [x["train_seconds"] for x in b]
        cost = "–" if max(train) == 0 else f"{sum(train) / len(b):.0f} [{min(train):.0f}, {max(train):.0f}]"
        test = sum(x["test_seconds"] for x in b) / len(b)
        lines.append(f"| {r['policy']} | {labels} | {len(b)} | {cost} | {test:.0f} |")
    lines += ["", "Wall-clock as logged by each run (train.csv `wall_seconds`, pre-training included; test: the "
              "evaluation of metrics.json), on whatever machine and load the run had."]
    return lines


def load_results(paths: Iterable[str | Path], partial: bool = False) -> list[dict[str, Any]]:
    """Read metrics.json files (a run folder or the file itself), each with its ``budget`` (:func:`run_budget`).

    A ``pretrain/`` folder (the PPO stage of a pipeline, docs/training.md) becomes the row
    ``<policy> (pre-training)``. A missing file raises naming it, unless ``partial`` (a sweep still
    running), where it is skipped.
    """
    out = []
    for p in paths:
        p = Path(p)
        f = p / "metrics.json" if p.is_dir() else p
        if not f.exists():
            if partial:
                continue
            raise FileNotFoundError(f"no metrics.json at {f} (a run still in progress? --partial skips those)")
        result = json.loads(f.read_text())
        if f.parent.name == "pretrain":  # a pipeline's first stage is a row of its own (the "before" row)
            result["policy"] = f"{result['policy']} (pre-training)"
        result["budget"] = run_budget(f.parent, result)
        out.append(result)
    return out
