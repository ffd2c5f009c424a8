#!/bin/bash
# The query study of docs/training.md § Learned reward (scope 5 of issue 15): one rollout of the seed-0 PPO stage,
# each variant's reward fitted on 300 labels, agreement with the oracle on 1000 fresh pairs.
cd "$(dirname "$0")/../.."
export WANDB_MODE=disabled
CK=${CK:-outputs/issue15/accept/navidiff/seed0/pretrain/checkpoint.pt}
P="algo.learned_reward=all algo.reward_inputs=raw algo.reward_net=mlp algo.reward_lr=3e-4 algo.reward_epochs=50 algo.reward_target_acc=0.97 algo.reward_patience=10"
.venv/bin/python recipes/query_study.py --checkpoint $CK --collect "threads=1" --seeds ${SEEDS:-0} --out outputs/issue15/query_study \
  --variant "paper=$P" --variant "residual_mlp=$P algo.learned_reward=residual" --variant "navidiff=" \
  --variant "navidiff_uniform=algo.query_selection=uniform" --variant "mistake=algo.teacher=mistake" \
  --variant "noisy=algo.teacher=noisy" --variant "skip=algo.teacher=skip" --variant "myopic=algo.teacher=myopic" \
  --variant "equal=algo.teacher=equal"
