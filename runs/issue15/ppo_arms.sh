#!/usr/bin/env bash
# Issue 15 with experiment=navidiff's RLHF stage on PPO (algo=rlhf_ppo, 2026-12-21): from each acceptance run's PPO
# checkpoint, the stage on the learned reward (residual: experiment=navidiff as it is), on the teachers' true reward
# (oracle) and on the env reward (env). JOBS="arm:seed ..." in order; LR: the stage's lr (default 1e-3, that of these
# records; experiment=navidiff's default is 3e-4 since 2026-12-21: LR=3e-4 NAME=ppo_lr3e-4); NAME: run-name prefix
# (default ppo). Run from the repository root.
cd "$(dirname "$0")/../.."
export WANDB_MODE=offline
for job in ${JOBS:-residual:1 residual:0 residual:2 oracle:1 oracle:2 oracle:0 env:1 env:0 env:2}; do
  arm=${job%%:*} s=${job##*:}
  ${PY:-.venv/bin/python} recipes/train.py experiment=navidiff seed=$s pretrain=null \
    algo.init_from=outputs/issue15/accept/navidiff/seed$s/pretrain/checkpoint.pt algo.learned_reward=$arm algo.lr=${LR:-1e-3} \
    experiment_name=${NAME:-ppo}_$arm output_dir=outputs/issue15/rlhf_ppo train.progress=false threads=1
done
