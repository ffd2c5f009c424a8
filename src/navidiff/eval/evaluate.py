"""One evaluation protocol for every policy: the same fixed test episodes, the same metrics.

``evaluate(policy, cfg, out_dir)`` runs a robot policy (any TensorDictModule writing
``"action"`` from the env observation) on ``eval.episodes`` test episodes (500 by default) for
each human count of ``eval.humans`` (5 / 10 / 15 by default), batched: all episodes of a
setting are the envs of one ``CrowdNavEnv``, seeded from the **test seed stream**
(``TEST_SEED_BASE``), which no training code draws from. The scenes of episode ``i`` therefore
depend only on (setting, ``i``, episodes), never on the policy. Writes into ``out_dir``:

- ``metrics.json``: every summary number with its interval per setting, the composed config, the
  git revision, the seeds, the social score version;
- ``table.md``: the paper's Table I layout (success rate and social score at each human count);
- ``episodes.csv``: one row per episode and setting;
- ``chart.png``: success / collision / timeout rate and social score per setting (Fig. 3 style);
- ``trajectory_h<humans>_ep<i>.png`` for each episode of ``eval.render_episodes`` (Fig. 4 style),
  and ``episode_h<humans>_ep<i>.gif`` of the first of them when ``eval.gif`` is true.

``eval.humans: null`` evaluates the env's own ``num_humans`` only (replay scenes, where it is the
slot count of the recording).
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictModule
from tqdm import tqdm

from navidiff import keys
from navidiff.files import read_file
from navidiff.envs.factory import make_env
from navidiff.eval.metrics import SOCIAL_SCORE_VERSION, per_episode, summarize
from navidiff.eval.render import animate_episode, bar_chart, plot_episode
from navidiff.eval.report import table_markdown
from navidiff.eval.rollout import concat_records, rollout_events
from navidiff.sim.scenarios import PlacementError
from navidiff.sim.validate import check_preference

TEST_SEED_BASE = 2_000_000_000  # test stream; training and validation seeds stay far below it
REPO_ROOT = Path(__file__).resolve().parents[3]


def test_seed(humans: int) -> int:
    """Seed of the test setting with ``humans`` humans (identical for every policy)."""
    return TEST_SEED_BASE + int(humans)


def provenance() -> dict[str, str]:
    """What produced a report: ``{"git", "torch", "cpu"}`` (the CPU's vector capability torch dispatches to, e.g.
    ``AVX2`` / ``AVX512``: the same seed and code train differently on CPUs whose kernels round differently,
    docs/training.md § Seeds)."""
    return {"git": git_revision(), "torch": torch.__version__, "cpu": torch.backends.cpu.get_cpu_capability()}


def git_revision() -> str:
    """``git describe``-like revision of the repo (``-dirty`` when modified), or ``unknown``."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True,
                             timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO_ROOT,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return (rev + ("-dirty" if dirty else "")) if rev else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def load_policy(path: str | Path) -> TensorDictModule:
    """A policy saved with ``torch.save``: the module itself, or a dict holding it under ``"policy"``.

    Raises ``FileNotFoundError`` naming the path when it is missing, ``TypeError`` when the file
    holds no TensorDictModule. (Training checkpoints add their own format on top of this.)
    """
    return load_policy_and_config(path)[0]


def load_policy_and_config(path: str | Path) -> tuple[TensorDictModule, dict[str, Any] | None]:
    """`load_policy`'s module and the config stored beside it (a run's ``policy.pt`` holds ``"config"``), or None."""
    path = Path(path)
    obj = read_file(path, "checkpoint")
    config = obj.get("config") if isinstance(obj, dict) else None
    if isinstance(obj, dict) and "policy" in obj:
        obj = obj["policy"]
    if not isinstance(obj, TensorDictModule):
        raise TypeError(f"checkpoint={str(path)!r}: holds {type(obj).__name__}, expected a TensorDictModule "
                        "or a dict with one under 'policy'")
    return obj, config


def recap(policy: TensorDictModule, speed_cap: str | None, name: str, source: str, select: str | None = None,
          select_node: Mapping[str, Any] | None = None) -> tuple[TensorDictModule, str]:
    """``eval.speed_cap`` and ``eval.select`` applied to a loaded checkpoint: ``null`` keeps each as saved;
    ``speed_cap`` ``none`` / ``deploy`` rebuilds a `navidiff.deploy.DeployPolicy` without / with the speed cap
    (`navidiff.deploy.policy.with_speed_cap`), ``select`` ``none`` / ``preference`` without / with the preference
    selection (the settings of ``select_node``, the run config's ``select``). A policy so changed is reported as
    ``<name>_uncapped`` / ``<name>_capped`` and ``<name>_noselect`` / ``<name>_select``. Anything but a
    DeployPolicy raises."""
    from navidiff.deploy.policy import DeployPolicy, rebuild
    from navidiff.deploy.select import check_select

    if speed_cap is None and select is None:
        return policy, name
    if not isinstance(policy, DeployPolicy):
        field = "speed_cap" if speed_cap is not None else "select"
        raise ValueError(f"eval.{field}={speed_cap if speed_cap is not None else select!r}: checkpoint={source!r} "
                         f"holds a {type(policy).__name__}, not a DeployPolicy (a training run's policy.pt); use "
                         f"eval.{field}=null")
    settings = None if select is None else check_select({**dict(select_node or {}), "mode": select})
    changed = rebuild(policy, None if speed_cap is None else speed_cap == "deploy", settings)
    if changed is policy:
        return policy, name
    if changed.speed_cap != policy.speed_cap:
        name += "_capped" if changed.speed_cap else "_uncapped"
    if changed.select != policy.select:
        name += "_select" if changed.select.on else "_noselect"
    return changed, name


def recap_config(policy: TensorDictModule, cfg: DictConfig, name: str, source: str) -> tuple[TensorDictModule, str]:
    """`recap` with ``cfg``'s ``eval.speed_cap``, ``eval.select`` and ``select`` node (recipes/evaluate.py, navigate.py)."""
    node = OmegaConf.to_container(cfg.select, resolve=True) if cfg.get("select") is not None else None
    return recap(policy, cfg.eval.get("speed_cap"), name, source, cfg.eval.get("select"), node)


# The fields a trained policy's inputs and outputs are defined by: a policy evaluated where any differs
# reads its observations or writes its actions in another meaning (a unicycle (v, w) read as (vx, vy) ...).
POLICY_ENV_FIELDS = ("env.robot.kinematics", "env.time_step", "env.robot.v_pref", "env.robot.max_angular_speed",
                     "action_frame", "history")


_ABSENT = object()


def _select(config: Mapping[str, Any], path: str) -> Any:
    node: Any = config
    for part in path.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return _ABSENT
        node = node[part]
    return node


def config_mismatches(stored: Mapping[str, Any] | None, cfg: DictConfig) -> list[str]:
    """The `POLICY_ENV_FIELDS` where a policy's stored training config and ``cfg`` differ, one line each.

    ``max_angular_speed`` counts only for unicycle robots; a field the stored config lacks (older files)
    is not compared; ``stored=None`` (a bare module) compares nothing.
    """
    if stored is None:
        return []
    ours = OmegaConf.to_container(cfg, resolve=True)
    unicycle = "unicycle" in (_select(stored, "env.robot.kinematics"), _select(ours, "env.robot.kinematics"))
    lines = []
    for path in POLICY_ENV_FIELDS:
        if path.endswith("max_angular_speed") and not unicycle:
            continue
        theirs, mine = _select(stored, path), _select(ours, path)
        if theirs is not _ABSENT and theirs != mine:
            lines.append(f"{path}={mine!r} here, the policy was trained with {path}={theirs!r}")
    return lines


def check_policy_config(stored: Mapping[str, Any] | None, cfg: DictConfig, source: str) -> list[str]:
    """Raises (or, with ``eval.allow_config_mismatch: true``, returns for a warning) `config_mismatches`."""
    lines = config_mismatches(stored, cfg)
    if lines and not cfg.eval.get("allow_config_mismatch", False):
        raise ValueError(f"checkpoint={source!r} does not fit this env: " + "; ".join(lines)
                         + ". Set those fields to the policy's values on the command line, or pass "
                         "eval.allow_config_mismatch=true to evaluate it anyway")
    return lines


def with_preference(cfg: DictConfig, preference: Sequence[float], field: str = "eval.test_preference") -> DictConfig:
    """A copy of ``cfg`` whose env gives every episode ``preference`` = (social_distance m, passing_side -1/0/+1,
    speed_fraction); a bad value raises naming ``field``. A fixed preference draws nothing from the env's
    preference generator, so the scenes stay those of the seed."""
    d, side, f = check_preference(preference, field)
    sub = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    sub.env.preference.social_distance_range = [d, d]
    sub.env.preference.sides = [int(side)]
    sub.env.preference.speed_fraction_range = [f, f]
    return sub


def evaluate_setting(
    policy: TensorDictModule, cfg: DictConfig, humans: int, episodes: int,
    on_step: Callable[[int], None] | None = None, seed: int | None = None, bootstrap: int | None = None,
) -> tuple[dict[str, Any], dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """Run ``episodes`` episodes with ``humans`` humans; returns summary, per-episode values, record.

    ``seed`` defaults to the test stream (``test_seed(humans)``); training validation passes its
    own stream. ``bootstrap`` defaults to ``cfg.eval.bootstrap`` resamples. Episodes run in batches of
    ``eval.batch_size`` (null: all at once); episode i is the same in any split (`navidiff.sim.rng`).
    """
    env_cfg = OmegaConf.to_container(cfg.env, resolve=True)
    env_cfg["num_humans"] = int(humans)
    seed = test_seed(humans) if seed is None else int(seed)
    ev = cfg.eval
    chunk = int(ev.get("batch_size") or episodes)
    records = []
    for first in range(0, episodes, chunk):  # episode i is slot i's first episode, whatever the chunk
        env = make_env(env_cfg, batch_size=min(chunk, episodes - first), device=cfg.device, dtype=cfg.dtype,
                       seed=seed, transforms=False, first_slot=first)
        if hasattr(policy, "reset"):  # a stateful policy (DeployPolicy's observation window) starts afresh
            policy.reset()
        progress = None if on_step is None else (lambda done, first=first: on_step(first + done))
        with torch.no_grad():
            records.append(rollout_events(env, policy, on_step=progress))
    record = concat_records(records)
    values = per_episode(record, discomfort_dist=float(ev.discomfort_dist), gamma=float(ev.gamma))
    n_boot = int(ev.bootstrap) if bootstrap is None else int(bootstrap)
    summary = summarize(values, bootstrap=n_boot, seed=int(ev.bootstrap_seed))
    return summary, values, record


def evaluate(
    policy: TensorDictModule, cfg: DictConfig, out_dir: str | Path, policy_name: str,
    humans: Sequence[int] | None = None, progress: bool = True, tested: str | None = None,
) -> dict[str, Any]:
    """Evaluate ``policy`` on every setting and write metrics.json, table.md and episodes.csv.

    ``tested`` (a training run's ``policy.pt`` or ``policy_best.pt``) is recorded in metrics.json.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    test_pref = cfg.eval.get("test_preference")
    if test_pref is not None:  # Table I: every policy at the same preference, whatever it was trained with
        test_pref = list(check_preference(test_pref, "eval.test_preference"))  # floats, for metrics.json
        cfg = with_preference(cfg, test_pref)
    if humans is None:
        humans = cfg.eval.humans if cfg.eval.humans is not None else [cfg.env.num_humans]
    humans = [int(h) for h in humans]
    episodes = int(cfg.eval.episodes)
    settings: dict[str, Any] = {}
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for h in humans:
        bar = tqdm(total=episodes, desc=f"{policy_name} humans={h}", unit="ep", disable=not progress, leave=False)
        try:
            summary, values, record = evaluate_setting(policy, cfg, h, episodes,
                                                       on_step=lambda done: bar.update(done - bar.n))
        except PlacementError as err:
            raise ValueError(f"eval.humans={humans}: {h} humans cannot be placed in this env's test scenes "
                             f"({err})") from err
        bar.close()
        _render(record, summary, cfg.eval, out, h)
        summary["seed"] = test_seed(h)
        settings[str(h)] = summary
        rows.extend(_episode_rows(h, values))
    result = {
        "policy": policy_name,
        "social_score_version": SOCIAL_SCORE_VERSION,
        "episodes_per_setting": episodes,
        "humans": humans,
        "settings": settings,
        "test_seed_base": TEST_SEED_BASE,
        "test_preference": test_pref,
        **({"tested": tested} if tested else {}),
        **provenance(),
        "seconds": round(time.perf_counter() - t0, 3),
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    write_json(out / "metrics.json", result)
    (out / "table.md").write_text(table_markdown([result]))
    bar_chart({f"{policy_name} ({h})": s for h, s in settings.items()}, out / "chart.png",
              title=f"{policy_name}: {episodes} test episodes per setting")
    _write_csv(out / "episodes.csv", rows)
    return result


def _render(record: dict[str, torch.Tensor], summary: dict[str, Any], ev: DictConfig, out: Path, humans: int) -> None:
    """Trajectory figures (and optionally a GIF) of the chosen test episodes of one setting."""
    chosen = [int(i) for i in (ev.render_episodes or []) if int(i) < int(record["event"].shape[0])]
    for n, i in enumerate(chosen):
        name = keys.EVENT_NAMES[int(record["event"][i])]
        plot_episode(record, i, out / f"trajectory_h{humans}_ep{i}.png", title=f"{humans} humans, episode {i}: {name}")
        if ev.gif and n == 0:
            animate_episode(record, i, out / f"episode_h{humans}_ep{i}.gif", title=f"{humans} humans, episode {i}")


def _episode_rows(humans: int, values: dict[str, torch.Tensor]) -> list[dict[str, Any]]:
    cols = {k: v.detach().cpu().tolist() for k, v in values.items() if v.dim() == 1}
    n = len(next(iter(cols.values())))
    return [{"humans": humans, "episode": i, **{k: c[i] for k, c in cols.items()}} for i in range(n)]


def _clean(x: Any) -> Any:
    """NaN / inf -> None so that metrics.json is strict JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def write_json(path: Path, obj: Any) -> None:
    """``obj`` as strict JSON (NaN / inf as null) into ``path``, atomically (a temporary file, then a rename)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_clean(obj), indent=2, allow_nan=False))
    tmp.replace(path)


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        return
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()})


__all__ = ["TEST_SEED_BASE", "evaluate", "evaluate_setting", "git_revision", "load_policy", "load_policy_and_config",
           "recap", "test_seed", "with_preference", "write_json"]
