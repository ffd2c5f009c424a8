"""RLHF: SAC on a reward learned from preferences over trajectory segments (PEBBLE schedule).

`run_rlhf(cfg)` is `navidiff.train.off_policy.run_sac` with a `PreferenceFeedback`:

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
the learned reward prefers the segment the true social reward prefers).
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
from navidiff.rlhf.reward_model import RewardModel, RewardRelabel, features_from_td, relabel_buffer
from navidiff.rlhf.segments import STATE_KEYS, episodes_from_rollout, sample_segments
from navidiff.rlhf.teachers import SocialRewardConfig, make_teacher, social_reward

__all__ = ["PreferenceFeedback", "check_rlhf", "run_rlhf"]

SELECTIONS = ("uniform", "disagreement")
_WINDOW_KEYS = (*STATE_KEYS, keys.EVENT)  # root and ("next", ...) keys the segment cutter needs


LEARNED_REWARDS = ("all", "social")  # algo.learned_reward: what the reward model replaces


def check_rlhf(algo: DictConfig) -> None:
    """Start-up checks of the feedback fields of ``algo=rlhf``."""
    for name in ("segment_length", "seed_frames", "num_interact", "queries_per_round", "max_feedback",
                 "candidate_factor", "episode_fifo", "reward_members", "reward_k_nearest", "reward_epochs",
                 "reward_batch"):
        v = algo.get(name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"algo.{name}={v!r}: must be an integer >= 1")
    pad = algo.get("segment_tail_pad", 0)
    if isinstance(pad, bool) or not isinstance(pad, int) or not 0 <= pad < algo.segment_length:
        raise ValueError(f"algo.segment_tail_pad={pad!r}: must be an integer in [0, segment_length - 1 = "
                         f"{algo.segment_length - 1}]")
    if algo.get("learned_reward", "all") not in LEARNED_REWARDS:
        raise ValueError(f"algo.learned_reward={algo.learned_reward!r}: allowed: {', '.join(LEARNED_REWARDS)}")
    if algo.query_selection not in SELECTIONS:
        raise ValueError(f"algo.query_selection={algo.query_selection!r}: allowed: {', '.join(SELECTIONS)}")
    if algo.teacher != "human":
        make_teacher(algo.teacher)  # raises naming the allowed presets
    if not algo.reward_lr > 0:
        raise ValueError(f"algo.reward_lr={algo.reward_lr!r}: must be > 0")


class PreferenceFeedback:
    """The preference stage plugged into `run_sac` (see the module docstring)."""

    def __init__(self, cfg: DictConfig) -> None:
        algo = cfg.algo
        check_rlhf(algo)
        self.algo, self.seed = algo, int(cfg.seed)
        weights = dict(cfg.get("preference_reward") or {})
        self.social = SocialRewardConfig(**weights, dt=float(cfg.env.time_step))
        self.teacher = None if algo.teacher == "human" else make_teacher(algo.teacher)
        self.oracle = make_teacher("oracle")
        Path(str(algo.label_store)).parent.mkdir(parents=True, exist_ok=True)
        self.store = LabelStore(str(algo.label_store))
        self.use_heading = str(cfg.env.robot.kinematics) == "unicycle"
        self.model = RewardModel(k=int(algo.reward_k_nearest), use_heading=self.use_heading,
                                 members=int(algo.reward_members), lr=float(algo.reward_lr),
                                 generator=torch.Generator().manual_seed(self.seed))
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
        keep = batch.select(*_WINDOW_KEYS, (keys.NEXT, keys.ROBOT_STATE), (keys.NEXT, keys.REWARD),
                            (keys.NEXT, keys.DONE), *[(keys.NEXT, k) for k in _WINDOW_KEYS]).clone()
        self.window.append(keep)
        while sum(w.shape[-1] for w in self.window) - self.window[0].shape[-1] >= self.window_steps:
            self.window.pop(0)
        if self.trained:
            self._relabel(batch)
        return batch

    def maybe_update(self, frames: int, buffer: ReplayBuffer) -> dict[str, float]:
        """A feedback round when due: queries, labels, reward-model fit, buffer relabelling; its stats."""
        if frames < self.next_round or self.labels_total() >= int(self.algo.max_feedback):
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
        if stats:  # a model was fitted on this round's labels: the buffer gets its rewards
            relabel_buffer(buffer, self.model, action_frame="executed", terminal=self.terminal)
        else:
            warnings.warn(f"feedback round {self.rounds}: {len(self.store.pairs()[2])} usable label(s) so far "
                          "(needs >= 2), no reward model fitted; the replay buffer and new batches keep "
                          + ("the previous model's rewards" if self.trained else "the env reward"),
                          RuntimeWarning, stacklevel=2)
        stats.update({"rlhf_round": self.rounds, "rlhf_labels": self.labels_total(), "rlhf_new_labels": new,
                      "rlhf_fitted": float(bool(stats)), **outcomes,
                      "rlhf_oracle_agreement": self.oracle_agreement(), "rlhf_seconds": time.perf_counter() - t0})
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

    def _relabel(self, batch: TensorDictBase) -> None:
        relabel = RewardRelabel(self.model, action_frame="executed", terminal=self.terminal)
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
        return features_from_td(seg, self.model.config["k"], self.use_heading, action_frame="world")

    def _queries(self) -> tuple[Any, Any, str]:
        q = int(self.algo.queries_per_round)
        disputed = self.algo.query_selection == "disagreement" and self.trained
        n = q * (int(self.algo.candidate_factor) if disputed else 1)
        segs = self._segments(2 * n)
        if segs is None:
            return None, None, ""
        left, right = segs[:n], segs[n:]
        if disputed:
            idx = self.model.select_by_disagreement(self._features(left), self._features(right), q)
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
        left, right = self._features(self._stack(left_ids)), self._features(self._stack(right_ids))
        hist = self.model.train(left, right, prefs, epochs=int(self.algo.reward_epochs),
                                batch=int(self.algo.reward_batch), generator=self.gen)
        self.trained = True
        return {"rlhf_reward_val_acc": float(hist["best_acc"]), "rlhf_reward_epochs": len(hist["loss"])}

    def oracle_agreement(self, pairs: int = 200) -> float:
        """Share of fresh non-equal pairs where the learned reward prefers the oracle's choice (nan: none)."""
        segs = self._segments(2 * pairs)
        if segs is None or not self.trained:
            return math.nan
        left, right = segs[:pairs], segs[pairs:]
        r_l, r_r = social_reward(left, self.social).sum(-1), social_reward(right, self.social).sum(-1)
        m_l = self.model.predict(self._features(left)).sum(-1)
        m_r = self.model.predict(self._features(right)).sum(-1)
        decided = r_l != r_r
        if not bool(decided.any()):
            return math.nan
        return float(((m_r > m_l) == (r_r > r_l))[decided].float().mean())


def run_rlhf(cfg: DictConfig) -> dict[str, Any]:
    """`run_sac` on the learned reward, with a `PreferenceFeedback` (``algo=rlhf``)."""
    from navidiff.train.off_policy import run_sac

    feedback = PreferenceFeedback(cfg)
    try:
        return run_sac(cfg, feedback)
    finally:
        feedback.store.close()
