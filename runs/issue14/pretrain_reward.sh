#!/usr/bin/env bash
# Issue 14 scope 3: NaviDIFF's PPO stage (experiment=navidiff algo=ppo pretrain=null with the pretrain node's values,
# 200k frames, per-episode preferences) with one change per run, then the Table P grid of its final policy (10 humans,
# 500 test episodes per point). JOBS="name:seed:overrides ..." (overrides comma-separated), e.g.
#   JOBS="nd_ppo_true:0:algo.train_reward=preference nd_ppo_side6:0:model.ph.side_force=6.0" bash runs/issue14/pretrain_reward.sh
# Records: outputs/issue14/<name>/seed<N> (training), outputs/issue14/table_p_scenes/<name>/seed<N> (grid).
# Run from the repository root; PY / PYTHONPATH pick the interpreter and the code (a snapshot worktree).
cd "$(dirname "$0")/../.."
export WANDB_MODE=offline
T="recipes/train.py experiment=navidiff algo=ppo pretrain=null algo.num_envs=64 algo.rollout_steps=25
   algo.total_frames=200000 algo.lr=1e-3 algo.anneal_lr=true output_dir=outputs/issue14 train.progress=false threads=1"
P="recipes/evaluate.py eval.preferences=grid eval.humans=[10] eval.render_episodes=[] threads=1"
for job in $JOBS; do
  IFS=: read -r name seed over <<< "$job"
  run=outputs/issue14/$name/seed$seed
  [ -f $run/policy.pt ] || ${PY:-.venv/bin/python} $T seed=$seed experiment_name=$name ${over//,/ }
  [ -f $run/policy.pt ] || continue  # stopped before the end: the same command resumes it
  [ -f outputs/issue14/table_p_scenes/$name/seed$seed/preferences.json ] && continue
  WANDB_MODE=disabled ${PY:-.venv/bin/python} $P checkpoint=$run/policy.pt seed=$seed \
    hydra.run.dir=outputs/issue14/table_p_scenes/$name/seed$seed
done
