#!/bin/bash
# Issue 15 scope 4: the RLHF stage's SAC budget from the acceptance runs' PPO checkpoints on (a) the env reward,
# (b) the teachers' true reward; the learned-reward arm is the acceptance run itself (outputs/issue15/accept).
# Resumes with the same command. ARMS / SEEDS select; runs sequentially.
cd "$(dirname "$0")/../.."
export WANDB_MODE=offline
for s in ${SEEDS:-1 2 0}; do
  for arm in ${ARMS:-env oracle}; do
    .venv/bin/python recipes/train.py experiment=navidiff seed=$s pretrain=null \
      algo.init_from=outputs/issue15/accept/navidiff/seed$s/pretrain/checkpoint.pt algo.learned_reward=$arm \
      experiment_name=ctl_$arm output_dir=outputs/issue15/scope4 train.progress=false threads=1
  done
done
