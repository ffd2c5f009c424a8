"""RLHF: SAC (or PPO) on a reward learned from preferences over trajectory segments (PEBBLE schedule).

`run_rlhf(cfg)` is `navidiff.train.off_policy.run_sac` with a `PreferenceFeedback` (``algo=rlhf``), or
`navidiff.train.on_policy.run_ppo` with one (``algo=rlhf_ppo``: the same feedback rounds, each collected
PPO batch relabelled before its advantages are computed; no replay buffer to relabel):

1. every collected batch is kept in a per-env window (the last ``episode_fifo`` finished episodes'
   worth of steps) and, once a reward model exists, its ``("next", "reward")`` is relabelled with
   the ensemble mean before it enters the replay buffer;
2. after ``seed_frames`` and then every ``num_interact`` frames, until ``max_feedback`` labels:
   segments of H = ``segment_length`` steps are cut from the window (terminated episodes padded with
   flagged absorbing steps, `navidiff.rlhf.segments`), ``candidate_factor x queries_per_round``
   candidate pairs are drawn and the ``queries_per_round`` most disputed by the ensemble are asked
   (``query_selection: disagreement``; uniform before the first model and with ``uniform``);
3. a scripted B-Pref teacher answers on the true social reward (`navidiff.rlhf.teachers`,
   ``preference_reward`` weights) -- or, with ``teacher: human``, the queries wait in the label
   store for people on ``recipes/label.py``; every pair and label is written to the SQLite store;
4. the ensemble is refitted on every label so far (Bradley-Terry, early stopping) and the whole
   replay buffer is relabelled.

Each round logs the number of labels, the model's held-out accuracy and its agreement with the
oracle teacher on fresh pairs (``rlhf_oracle_agreement``: the share of fresh non-equal pairs where
the learned reward prefers the segment the true social reward prefers; ``rlhf_env_agreement``: the
same for the env reward alone, the bar the labels must clear).
"""
from __future__ import annotations

import math
import time
import warnings
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.data import ReplayBuffer

from navidiff import keys
from navidiff.rlhf.label_store import LabelStore
from navidiff.rlhf.reward_model import (
    NETS, SELECT_BY, RewardModel, RewardRelabel, keep_outcomes, relabel_buffer,
)
from navidiff.rlhf.segments import ABSORBING, STATE_KEYS, episodes_from_rollout, sample_segments
from navidiff.rlhf.teachers import make_teacher, social_reward
from navidiff.train.loop import env_return
from navidiff.train.true_reward import keep_env_reward, relabel_true, social_config, true_return

__all__ = ["PreferenceFeedback", "check_rlhf", "run_rlhf", "window_keys"]

SELECTIONS = ("uniform", "disagreement")
_WINDOW_KEYS = (*STATE_KEYS, keys.EVENT)  # root and ("next", ...) keys the segment cutter needs


def window_keys() -> tuple:
    """The keys of a collected batch that `PreferenceFeedback.on_batch` keeps for cutting segments."""
    return (*_WINDOW_KEYS, (keys.NEXT, keys.ROBOT_STATE), (keys.NEXT, keys.REWARD), (keys.NEXT, keys.DONE),
            *[(keys.NEXT, k) for k in _WINDOW_KEYS])


LEARNED_REWARDS = ("all", "social", "residual")  # algo.learned_reward: what the reward model replaces
BASELINE_REWARDS = ("env", "oracle")  # ... or no feedback at all: the env reward / the teachers' true reward (issue 15's controls)
REWARD_INPUTS = ("raw", "compliance")  # algo.reward_inputs: the reward model's step features (navidiff.rlhf.reward_model)


def check_rlhf(algo: DictConfig) -> None:
    """Start-up checks of the feedback fields of ``algo=rlhf``."""
    for name in ("segment_length", "seed_frames", "num_interact", "queries_per_round", "max_feedback",
                 "candidate_factor", "episode_fifo", "reward_members", "reward_k_nearest", "reward_epochs",
                 "reward_batch", "reward_patience"):
        v = algo.get(name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"algo.{name}={v!r}: must be an integer >= 1")
    pad = algo.get("segment_tail_pad", 0)
    if isinstance(pad, bool) or not isinstance(pad, int) or not 0 <= pad < algo.segment_length:
        raise ValueError(f"algo.segment_tail_pad={pad!r}: must be an integer in [0, segment_length - 1 = "
                         f"{algo.segment_length - 1}]")
    if algo.get("reward_inputs", "raw") not in REWARD_INPUTS:
        raise ValueError(f"algo.reward_inputs={algo.reward_inputs!r}: allowed: {', '.join(REWARD_INPUTS)}")
    net = algo.get("reward_net", "mlp")
    if net not in NETS or (net == "linear" and algo.get("reward_inputs", "raw") != "compliance"):
        raise ValueError(f"algo.reward_net={net!r}: allowed: {', '.join(NETS)} (linear needs algo.reward_inputs="
                         f"compliance, got {algo.get('reward_inputs', 'raw')!r})")
    if algo.get("learned_reward", "all") not in (*LEARNED_REWARDS, *BASELINE_REWARDS):
        raise ValueError(f"algo.learned_reward={algo.learned_reward!r}: allowed: "
                         f"{', '.join((*LEARNED_REWARDS, *BASELINE_REWARDS))}")
    if algo.query_selection not in SELECTIONS:
        raise ValueError(f"algo.query_selection={algo.query_selection!r}: allowed: {', '.join(SELECTIONS)}")
    if algo.teacher != "human":
        make_teacher(algo.teacher)  # raises naming the allowed presets
    if not algo.reward_lr > 0:
        raise ValueError(f"algo.reward_lr={algo.reward_lr!r}: must be > 0")
    learned = algo.get("learned_reward", "all")
    if algo.get("best_by") == "trained" and not (learned in BASELINE_REWARDS or (learned == "residual" and net == "linear")):
        raise ValueError(f"algo.best_by='trained' with algo.learned_reward={learned!r} and algo.reward_net={net!r}: "
                         "validation scores the trained reward from the preference terms of its rollout, which "
                         "needs learned_reward=residual with reward_net=linear, or learned_reward env / oracle; "
                         "allowed otherwise: best_by return | success")
    if algo.get("reward_select", "accuracy") not in SELECT_BY:
        raise ValueError(f"algo.reward_select={algo.reward_select!r}: allowed: {', '.join(SELECT_BY)}")
    target = algo.get("reward_target_acc", 0.97)
    if isinstance(target, bool) or not isinstance(target, (int, float)) or not 0 < target <= 1:
        raise ValueError(f"algo.reward_target_acc={target!r}: must be a number in (0, 1] (1: never stop on it)")


class PreferenceFeedback:
    """The preference stage plugged into `run_sac` (see the module docstring)."""

    def __init__(self, cfg: DictConfig) -> None:
        algo = cfg.algo
        check_rlhf(algo)
        self.algo, self.seed = algo, int(cfg.seed)
        self.social = social_config(cfg)
        self.teacher = None if algo.teacher == "human" else make_teacher(algo.teacher)
        self.oracle = make_teacher("oracle")
        Path(str(algo.label_store)).parent.mkdir(parents=True, exist_ok=True)
        self.store = LabelStore(str(algo.label_store))
        self.use_heading = str(cfg.env.robot.kinematics) == "unicycle"
        self.residual = algo.get("learned_reward", "all") == "residual"  # reward = env reward + model
        # the controls of the same SAC stage without feedback: "env" trains on the env reward, "oracle" on the
        # teachers' true social reward of each step (the upper bound of what labels can teach); no rounds
        self.baseline = algo.get("learned_reward", "all") if algo.get("learned_reward") in BASELINE_REWARDS else None
        self.model = RewardModel(k=int(algo.reward_k_nearest), use_heading=self.use_heading,
                                 members=int(algo.reward_members), lr=float(algo.reward_lr),
                                 generator=torch.Generator().manual_seed(self.seed),
                                 compliance=algo.get("reward_inputs", "raw") == "compliance",
                                 zero_output=self.residual, net=str(algo.get("reward_net", "mlp")))
        self.gen = torch.Generator().manual_seed(self.seed + 7)
        self.window: list[TensorDictBase] = []
        self.window_steps = int(algo.episode_fifo) * int(cfg.env.time_limit / cfg.env.time_step) // int(algo.num_envs)
        self.window_steps = max(self.window_steps, 4 * int(algo.segment_length))
        self.trained, self.rounds, self.next_round = False, 0, int(algo.seed_frames)
        self.cache: dict[str, TensorDictBase] = {}
        rw = cfg.env.reward  # learned_reward=social: a success / collision step keeps the env's outcome reward
        self.terminal = (float(rw.success_reward), float(rw.collision_penalty)) \
            if algo.get("learned_reward", "all") == "social" else None

    # --- run_sac hooks -----------------------------------------------------------------------------
    def on_batch(self, batch: TensorDictBase) -> TensorDictBase:
        """Keeps the batch's steps for segment cutting; relabels its reward once a model exists."""
        keep = batch.select(*window_keys()).clone()
        self.window.append(keep)
        keep_env_reward(batch)  # before any relabel
        while sum(w.shape[-1] for w in self.window) - self.window[0].shape[-1] >= self.window_steps:
            self.window.pop(0)
        if self.baseline == "oracle":
            relabel_true(batch, self.social)
        elif self.trained:
            self._relabel(batch)
        return batch

    def maybe_update(self, frames: int, buffer: ReplayBuffer | None) -> dict[str, float]:
        """A feedback round when due: queries, labels, reward-model fit, relabelling of ``buffer`` (None: an
        on-policy stage, whose next batch is labelled by `on_batch`; it calls `relabel` on the current
        batch itself); its stats."""
        if self.baseline or frames < self.next_round or self.labels_total() >= int(self.algo.max_feedback):
            return {}
        t0 = time.perf_counter()
        self.next_round = frames + int(self.algo.num_interact)
        left, right, method = self._queries()
        if left is None:
            return {}
        before = self.labels_total()
        shown = torch.cat([left.get(keys.EVENT), right.get(keys.EVENT)])  # (2Q, H): the compared segments' events
        outcomes = {f"rlhf_{name}_share": float((shown == event).any(-1).double().mean())
                    for name, event in (("success", keys.EVENT_SUCCESS), ("collision", keys.EVENT_COLLISION))}
        new = self._answer(left, right, method)
        self.rounds += 1
        if self.teacher is None:  # people label asynchronously on recipes/label.py: count what arrived
            new = self.labels_total() - before
            if new == 0:
                warnings.warn(f"feedback round {self.rounds}: no labels arrived within algo.human_wait_s="
                              f"{self.algo.human_wait_s} s (teacher=human); answer the queries on recipes/label.py "
                              f"--store {self.algo.label_store}", RuntimeWarning, stacklevel=2)
        stats = self._fit()
        fitted = bool(stats)  # the fit's own stats, before the round's are added to them
        if fitted:  # a model was fitted on this round's labels: the buffer (SAC's) gets its rewards
            if buffer is not None:
                relabel_buffer(buffer, self.model, action_frame="executed", terminal=self.terminal,
                               residual=self.residual)
        else:
            warnings.warn(f"feedback round {self.rounds}: {len(self.store.pairs()[2])} usable label(s) so far "
                          "(needs >= 2), no reward model fitted; the replay buffer and new batches keep "
                          + ("the previous model's rewards" if self.trained else "the env reward"),
                          RuntimeWarning, stacklevel=2)
        weights = self.linear_weights()
        if weights is not None:  # the model's weights now, beside the teachers' -dt * (w_dist, w_speed, w_side)
            stats.update({f"rlhf_weight_{name}": float(w) for name, w in zip(("dist", "speed", "side"), weights)})
        stats.update({"rlhf_round": self.rounds, "rlhf_labels": self.labels_total(), "rlhf_new_labels": new,
                      "rlhf_fitted": float(fitted), **outcomes, "rlhf_teacher_accuracy": self.teacher_accuracy(),
                      **dict(zip(("rlhf_oracle_agreement", "rlhf_env_agreement"), self.agreements())),
                      "rlhf_seconds": time.perf_counter() - t0})
        return stats

    def state_dict(self) -> dict[str, Any]:
        return {"model": self.model.state_dict(), "trained": self.trained, "rounds": self.rounds,
                "next_round": self.next_round, "gen": self.gen.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.trained, self.rounds, self.next_round = state["trained"], state["rounds"], state["next_round"]
        self.gen.set_state(state["gen"])

    # --- pieces ------------------------------------------------------------------------------------
    def labels_total(self) -> int:
        return len(self.store.labels(include_skipped=True))

    def relabel(self, batch: TensorDictBase) -> TensorDictBase:
        """``batch``'s ``("next", "reward")`` under the current model (a batch `on_batch` has seen, so its
        env reward is kept: PPO's, after the round that fitted the model); the batch."""
        if self.trained and self.baseline is None:
            self._relabel(batch)
        return batch

    def _relabel(self, batch: TensorDictBase) -> None:
        relabel = RewardRelabel(self.model, action_frame="executed", terminal=self.terminal, residual=self.residual)
        nxt = batch.get(keys.NEXT)
        batch.set((keys.NEXT, keys.REWARD), relabel.reward(batch, nxt, nxt.get(keys.REWARD)))

    def _segments(self, count: int) -> TensorDictBase | None:
        if not self.window:
            return None
        episodes = episodes_from_rollout(torch.cat(self.window, dim=1))
        usable = (episodes.ended | (episodes.length >= int(self.algo.segment_length))).any()
        if len(episodes) == 0 or not bool(usable):
            return None
        return sample_segments(episodes, int(self.algo.segment_length), count, self.gen,
                               max_tail_pad=int(self.algo.get("segment_tail_pad", 0)))

    def _features(self, seg: TensorDictBase) -> torch.Tensor:
        return self.model.features(seg, action_frame="world")

    def _offset(self, left: TensorDictBase, right: TensorDictBase) -> torch.Tensor | None:
        """The known part of each pair's return difference (right - left): the env-return difference when
        the model learns a residual on the env reward (segments hold the env reward, 0 on absorbing steps)."""
        if not self.residual:
            return None
        return right.get(keys.REWARD).sum(-1) - left.get(keys.REWARD).sum(-1)

    def learned_return(self, seg: TensorDictBase) -> torch.Tensor:
        """(S,) return of segments under the reward the agent is trained on (the relabelled one)."""
        r = self.model.predict(self._features(seg))
        if self.residual:
            r = r + seg.get(keys.REWARD).to(r.dtype)
        elif self.terminal is not None:  # absorbing steps copy the final event: only the real last step counts
            event = torch.where(seg.get(ABSORBING), keys.EVENT_RUNNING, seg.get(keys.EVENT))
            r = keep_outcomes(r, event, self.terminal)
        return r.sum(-1)

    def trained_return(self, terms: dict[str, float]) -> float:
        """The mean discounted return of a validation rollout's `navidiff.train.loop.validation_terms` under the
        reward this stage trains on now: the env reward (``env``), plus the teachers' preference terms
        (``oracle``), plus the linear residual model's current weights on them (``residual``, 0 before a fit).
        Raises for a reward that is not linear in those terms (`check_rlhf` refuses it at start-up)."""
        if self.baseline == "env":
            return env_return(terms)
        if self.baseline == "oracle":
            return true_return(terms, self.social)
        w = self.linear_weights()
        if w is None:
            raise ValueError("trained_return: needs learned_reward=residual with reward_net=linear (or env / oracle)")
        return float(terms["env"] + w[0] * terms["dist"] + w[1] * terms["speed_rel"] + w[2] * terms["side"])

    def linear_weights(self) -> torch.Tensor | None:
        """(3,) float64: the ensemble-mean per-step reward of one unit of the gap shortfall (m), the speed
        deviation and the wrong-side flag under the linear residual model (0 before a fit); None for any other
        learned reward. The teachers' true reward has ``-dt * (w_dist, w_speed, w_side)``."""
        return self.model.linear_weights() if self.residual else None

    def _queries(self) -> tuple[Any, Any, str]:
        q = int(self.algo.queries_per_round)
        disputed = self.algo.query_selection == "disagreement" and self.trained
        n = q * (int(self.algo.candidate_factor) if disputed else 1)
        segs = self._segments(2 * n)
        if segs is None:
            return None, None, ""
        left, right = segs[:n], segs[n:]
        if disputed:
            idx = self.model.select_by_disagreement(self._features(left), self._features(right), q,
                                                    self._offset(left, right))
            left, right = left[idx], right[idx]
        return left, right, "disagreement" if disputed else "uniform"

    def _answer(self, left: TensorDictBase, right: TensorDictBase, method: str) -> int:
        ids_l = self.store.add_segments(left)
        ids_r = self.store.add_segments(right)
        for i, seg in zip(ids_l + ids_r, [*left.unbind(0), *right.unbind(0)]):
            self.cache[i] = seg
        qids = [self.store.add_query(a, b, method=method) for a, b in zip(ids_l, ids_r)]
        if self.teacher is None:  # people answer on recipes/label.py
            if self.algo.human_wait_s:
                time.sleep(float(self.algo.human_wait_s))
            return 0
        r_l, r_r = social_reward(left, self.social), social_reward(right, self.social)
        mean_step = float(torch.cat([r_l, r_r]).mean())
        pref, skipped = self.teacher.label(r_l, r_r, self.gen, mean_step)
        rows = [{"left": a, "right": b, "pref": None if bool(s) else float(p), "skipped": bool(s),
                 "teacher": self.teacher.name, "query_id": qid}
                for a, b, p, s, qid in zip(ids_l, ids_r, pref.tolist(), skipped.tolist(), qids)]
        self.store.add_labels(rows)
        return len(rows)

    def _stack(self, ids: list[str]) -> TensorDictBase:
        missing = [i for i in ids if i not in self.cache]
        if missing:
            for i, seg in zip(missing, self.store.segments(missing).unbind(0)):
                self.cache[i] = seg
        return torch.stack([self.cache[i] for i in ids], dim=0)

    def _fit(self) -> dict[str, float]:
        left_ids, right_ids, prefs = self.store.pairs()
        if len(prefs) < 2:
            return {}
        seg_l, seg_r = self._stack(left_ids), self._stack(right_ids)
        hist = self.model.train(self._features(seg_l), self._features(seg_r), prefs, epochs=int(self.algo.reward_epochs),
                                batch=int(self.algo.reward_batch), generator=self.gen, offset=self._offset(seg_l, seg_r),
                                target_acc=float(self.algo.get("reward_target_acc", 0.97)),
                                patience=int(self.algo.get("reward_patience", 10)),
                                select_by=str(self.algo.get("reward_select", "accuracy")))
        self.trained = True
        return {"rlhf_reward_val_acc": float(hist["best_acc"]), "rlhf_reward_epochs": len(hist["loss"])}

    def teacher_accuracy(self) -> float:
        """Share of the stored non-skipped labels on pairs the oracle decides that pick the oracle's segment
        (an "equal" label counts as wrong; nan: none)."""
        left_ids, right_ids, prefs = self.store.pairs()
        if not prefs.numel():
            return math.nan
        r_l = social_reward(self._stack(left_ids), self.social).sum(-1)
        r_r = social_reward(self._stack(right_ids), self.social).sum(-1)
        decided = r_l != r_r
        if not bool(decided.any()):
            return math.nan
        right = torch.where(prefs > 0.5, 1.0, torch.where(prefs < 0.5, 0.0, math.nan))
        return float((right == (r_r > r_l).float())[decided].float().mean())

    def agreements(self, pairs: int = 200) -> tuple[float, float]:
        """(learned, env): on ``pairs`` fresh pairs drawn as uniform queries are, the share of those the oracle
        decides where the reward the agent is trained on (`learned_return`), and where the env reward alone,
        prefers the oracle's segment. The second is the bar the first must clear for the labels to add
        anything (nan, nan: no model or no decided pair)."""
        segs = self._segments(2 * pairs)
        if segs is None or not self.trained:
            return math.nan, math.nan
        left, right = segs[:pairs], segs[pairs:]
        r_l, r_r = social_reward(left, self.social).sum(-1), social_reward(right, self.social).sum(-1)
        m_l, m_r = self.learned_return(left), self.learned_return(right)
        e_l, e_r = left.get(keys.REWARD).sum(-1), right.get(keys.REWARD).sum(-1)
        decided = r_l != r_r
        if not bool(decided.any()):
            return math.nan, math.nan
        want = (r_r > r_l)[decided]
        return float(((m_r > m_l)[decided] == want).float().mean()), float(((e_r > e_l)[decided] == want).float().mean())


def run_rlhf(cfg: DictConfig) -> dict[str, Any]:
    """`run_sac` (``algo=rlhf``) or `run_ppo` (``algo=rlhf_ppo``) on the learned reward, with a
    `PreferenceFeedback`."""
    feedback = PreferenceFeedback(cfg)
    try:
        if cfg.algo.name == "rlhf_ppo":
            from navidiff.train.on_policy import run_ppo

            return run_ppo(cfg, feedback)
        from navidiff.train.off_policy import run_sac

        return run_sac(cfg, feedback)
    finally:
        feedback.store.close()
