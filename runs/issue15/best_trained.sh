#!/usr/bin/env bash
# Issue 15, 2026-12-21: the RLHF stage of seed 1 (the acceptance run's PPO checkpoint) with algo.best_by=trained and
# the fine-tuning variants tried (docs/training.md § Why fine-tuning did not follow the preferences). Run from the
# repository root; RUNS="name:overrides ..." picks variants (default: all), SEED (default 1).
cd "$(dirname "$0")/../.."
export WANDB_MODE=offline
s=${SEED:-1}
declare -A V=(
  [trained_oracle]="algo.learned_reward=oracle"
  [trained_residual]="algo.learned_reward=residual"
  [oracle_alpha0.01]="algo.learned_reward=oracle algo.alpha_init=0.01"
  [oracle_utd24]="algo.learned_reward=oracle algo.updates_per_batch=24 algo.q_warmup_updates=1200"
)
for name in ${RUNS:-${!V[@]}}; do
  .venv/bin/python recipes/train.py experiment=navidiff seed=$s pretrain=null \
    algo.init_from=outputs/issue15/accept/navidiff/seed$s/pretrain/checkpoint.pt algo.best_by=trained ${V[$name]} \
    experiment_name=$name output_dir=outputs/issue15/best_trained train.progress=false threads=1
done
