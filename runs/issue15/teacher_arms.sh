#!/usr/bin/env bash
# Issue 15 scope 5: experiment=navidiff's RLHF stage (algo=rlhf_ppo, learned residual reward) from an acceptance run's
# PPO checkpoint with each B-Pref teacher (the oracle's run is ppo_arms.sh's residual arm), then its tested policy at
# 10 humans with each test episode's drawn preference (as eval_ppo_arms.sh). JOBS="teacher:seed ..."; EXTRA: more
# overrides of the stage; LR its lr (default 1e-3, that of these records, measured before experiment=navidiff moved to
# 3e-4); NAME the run-name prefix (default ppo_teacher). Run from the repository root.
cd "$(dirname "$0")/../.."
export WANDB_MODE=offline
for job in ${JOBS:-mistake:0 noisy:0 skip:0 myopic:0 equal:0}; do
  t=${job%%:*} s=${job##*:}
  run=outputs/issue15/rlhf_ppo/${NAME:-ppo_teacher}_$t/seed$s out=outputs/issue15/rlhf_ppo_pref/seed$s/${NAME:-ppo_teacher}_$t
  [ -f $run/metrics.json ] || ${PY:-.venv/bin/python} recipes/train.py experiment=navidiff seed=$s pretrain=null \
    algo.init_from=outputs/issue15/accept/navidiff/seed$s/pretrain/checkpoint.pt algo.teacher=$t algo.lr=${LR:-1e-3} $EXTRA \
    experiment_name=${NAME:-ppo_teacher}_$t output_dir=outputs/issue15/rlhf_ppo train.progress=false threads=1
  [ -f $out/metrics.json ] && continue
  tested=$(python3 -c "import json;print(json.load(open('$run/metrics.json'))['tested'].split()[0])")
  WANDB_MODE=disabled ${PY:-.venv/bin/python} recipes/evaluate.py experiment=navidiff checkpoint=$run/$tested seed=$s \
    eval.test_preference=null 'eval.humans=[10]' threads=1 hydra.run.dir=$out > /tmp/evalteacher_${s}_$t.log 2>&1
done
