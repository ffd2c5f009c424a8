#!/usr/bin/env bash
# Issue 15: the tested policy of each algo=rlhf_ppo arm (runs/issue15/ppo_arms.sh) at 10 humans, each test episode
# at its own drawn preference (eval.test_preference=null), as runs/issue15/eval_pref.sh does for the PPO stage.
# JOBS="arm:seed ..."; NAME as in ppo_arms.sh (NAME=ppo_lr3e-4: runs ppo_lr3e-4_<arm>, out lr3e-4_<arm>); run from the
# repository root.
cd "$(dirname "$0")/../.."
export WANDB_MODE=disabled
for job in ${JOBS:-residual:0 residual:1 residual:2 oracle:0 oracle:1 oracle:2 env:0 env:1 env:2}; do
  arm=${job%%:*} s=${job##*:}
  name=${NAME:-ppo}_$arm
  run=outputs/issue15/rlhf_ppo/$name/seed$s out=outputs/issue15/rlhf_ppo_pref/seed$s/${name#ppo_}
  [ -f $run/metrics.json ] || continue
  [ -f $out/metrics.json ] && continue
  tested=$(python3 -c "import json;print(json.load(open('$run/metrics.json'))['tested'].split()[0])")
  ${PY:-.venv/bin/python} recipes/evaluate.py experiment=navidiff checkpoint=$run/$tested seed=$s eval.test_preference=null \
    'eval.humans=[10]' threads=1 hydra.run.dir=$out > /tmp/evalppo_${s}_$arm.log 2>&1
done
