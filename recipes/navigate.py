"""From words to motion: parse a language command, run a policy on test scenes with its goal and preference.

    python recipes/navigate.py command="go to the kitchen and keep at least one metre from people" policy=orca
    python recipes/navigate.py command="walk slowly to the door passing people on the left" \
        checkpoint=outputs/navidiff/seed0/policy.pt
    python recipes/navigate.py command="'go to the door, slowly'" policy=orca   # a comma needs Hydra's inner quotes

The command is parsed by the ``language`` backend (conf/language/default.yaml, docs/language.md); its goal
becomes every episode's robot goal (``env.robot.goal``; the start stays the scene's) and its preference, with
unmentioned entries at the env's defaults, every episode's preference. ``navigate.episodes`` test episodes
(the test seed stream, ``env.num_humans`` humans) are run and ``navigate.json`` (the command, the preference
and every metric of docs/metrics.md with its 95 % interval, compliance included), a trajectory figure and,
with ``navigate.gif``, a GIF of the first episode go to the Hydra run folder. It warns when the policy does
not read the preference (only the goal then changes) and when a value lies outside the ``env.preference``
ranges a checkpoint was trained on; a command it cannot parse stops it with the parser's message.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from navidiff.deploy.planner import PlannerSettings, command_warnings, reads_preference
from navidiff.envs.factory import apply_threads, to_env_config
from navidiff.eval.evaluate import (
    check_policy_config, evaluate_setting, load_policy_and_config, recap_config, with_preference, write_json,
)
from navidiff.eval.config_check import check_eval_config
from navidiff.eval.render import animate_episode, plot_episode
from navidiff.language import make_parser
from navidiff.policies.factory import make_policy

CONF = str(Path(__file__).resolve().parents[1] / "conf")
SHOWN = (("success_rate", "success", 100.0, "%"), ("min_human_gap", "mean min gap to people", 1.0, "m"),
         ("distance_compliance", "steps at or beyond the asked distance", 100.0, "%"),
         ("speed_ratio", "speed / v_pref", 1.0, ""), ("side_compliance_pooled", "passes on the asked side", 100.0, "%"))


@hydra.main(version_base=None, config_path=CONF, config_name="config")
def main(cfg: DictConfig) -> None:
    apply_threads(cfg)
    nav = cfg.navigate
    if not cfg.command or not str(cfg.command).strip():
        raise ValueError("command is empty: give one, e.g. command=\"go to the door slowly\"")
    if int(nav.episodes) < 1:
        raise ValueError(f"navigate.episodes={nav.episodes!r}: must be an integer >= 1")
    command = make_parser(cfg.language).parse(str(cfg.command))  # CommandError: what was and was not understood
    env_cfg = to_env_config(cfg.env).validate()
    check_eval_config(cfg, settings=False)  # navigate runs env.num_humans, not eval.humans
    trained = None
    if cfg.checkpoint:
        (policy, trained), name = load_policy_and_config(cfg.checkpoint), Path(cfg.checkpoint).stem
        for line in check_policy_config(trained, cfg, str(cfg.checkpoint)):  # raises unless allowed
            warnings.warn(f"eval.allow_config_mismatch=true: {line}", stacklevel=1)
        policy, name = recap_config(policy, cfg, name, str(cfg.checkpoint))
    else:
        policy, name = make_policy(cfg.policy, env_cfg), str(cfg.policy.name)
    pr = env_cfg.preference
    preference = command.to_preference([pr.social_distance_range[0], float(pr.sides[0]), pr.speed_fraction_range[0]])
    settings = None if trained is None else PlannerSettings.from_config(trained)
    for reason in command_warnings(policy, settings, command, preference):
        warnings.warn(f"policy {name!r}: {reason}", UserWarning, stacklevel=1)
    run = with_preference(cfg, preference, "the command's preference")
    if command.goal is not None:
        run.env.robot.goal = [float(command.goal[0]), float(command.goal[1])]
    out = Path(HydraConfig.get().runtime.output_dir)
    OmegaConf.save(run, out / "config.yaml")
    summary, _, record = evaluate_setting(policy, run, int(cfg.env.num_humans), int(nav.episodes))
    write_json(out / "navigate.json", {"policy": name, "command": command.to_dict(), "preference": preference,
                                       "goal": None if command.goal is None else list(command.goal),
                                       "humans": int(cfg.env.num_humans), "reads_preference": reads_preference(policy),
                                       "summary": summary})
    plot_episode(record, 0, out / "navigate_ep0.png", title=f"{name}: {command.text}")
    if nav.gif:
        animate_episode(record, 0, out / "navigate_ep0.gif", title=f"{name}: {command.text}")
    print(f"{name}: {command.text!r} -> goal {command.goal}, preference {preference} "
          f"(distance m, side, speed fraction); {nav.episodes} episodes, {cfg.env.num_humans} humans")
    for key, label, scale, unit in SHOWN:
        value, ci = summary.get(key), summary.get(f"{key}_ci") or [None, None]
        n = 1 if unit == "%" else 2
        shown = "–" if value is None else f"{value * scale:.{n}f}{unit}" + (
            f" [{ci[0] * scale:.{n}f}, {ci[1] * scale:.{n}f}]" if None not in ci else "")
        print(f"  {label}: {shown}")
    print(f"report: {out / 'navigate.json'}")


if __name__ == "__main__":
    main()
