#!/bin/bash
# The scope-4 arms' tested policies at 10 humans with each episode's drawn preference (as eval_pref.sh), in parallel.
cd "$(dirname "$0")/../.."
export WANDB_MODE=disabled
for s in ${SEEDS:-1}; do
  for arm in ${ARMS:-env oracle}; do
    run=outputs/issue15/scope4/ctl_$arm/seed$s
    [ -f $run/metrics.json ] || continue
    [ -f outputs/issue15/scope4_pref/seed$s/$arm/metrics.json ] && continue
    rl=$(python3 -c "import json;print(json.load(open('$run/metrics.json'))['tested'].split()[0])")
    .venv/bin/python recipes/evaluate.py experiment=navidiff checkpoint=$run/$rl seed=$s eval.test_preference=null \
      'eval.humans=[10]' threads=1 hydra.run.dir=outputs/issue15/scope4_pref/seed$s/$arm > /tmp/evals4_${s}_$arm.log 2>&1 &
  done
done
wait
