#!/bin/bash
# Preference compliance of the PPO stage and the RLHF stage at 10 humans, each test episode at its own drawn
# preference (eval.test_preference=null: the env's per-episode draw of experiment=navidiff's ranges)
cd /work/main
export WANDB_MODE=disabled
ROOT=${1:-outputs/issue15/accept/navidiff}
OUT=${2:-outputs/issue15/accept_pref}
for s in ${SEEDS:-0 1 2}; do
  rl=$(python3 -c "import json;print(json.load(open('$ROOT/seed$s/metrics.json'))['tested'].split()[0])")
  for stage in ppo rlhf; do
    if [ $stage = ppo ]; then ck=$ROOT/seed$s/pretrain/policy.pt; else ck=$ROOT/seed$s/$rl; fi
    [ -f $OUT/seed$s/$stage/metrics.json ] && continue
    .venv/bin/python recipes/evaluate.py experiment=navidiff checkpoint=$ck seed=$s eval.test_preference=null \
      'eval.humans=[10]' threads=1 hydra.run.dir=$OUT/seed$s/$stage > /tmp/evalpref_${s}_$stage.log 2>&1
  done
done
