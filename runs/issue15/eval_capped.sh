#!/usr/bin/env bash
# Issue 15 with the speed cap on both stages: experiment=navidiff's deploy-capped RLHF stage (its tested policy,
# outputs/issue14/capped/navidiff/seed<N>) against its PPO stage rebuilt with the cap (eval.speed_cap=deploy; the PPO
# stages were saved before speed_cap existed), at 10 humans, each of the 500 test episodes at its own drawn
# preference (eval.test_preference=null), as runs/issue15/eval_pref.sh. Out: outputs/issue15/capped_pref/seed<N>/{ppo,rlhf}.
# Run from the repository root; PY picks the interpreter.
cd "$(dirname "$0")/../.."
export WANDB_MODE=disabled
PPO=(outputs/issue14/nd_ppo_base/seed0 outputs/issue15/accept/navidiff/seed1/pretrain outputs/issue15/accept/navidiff/seed2/pretrain)
for s in ${SEEDS:-0 1 2}; do
  run=outputs/issue14/capped/navidiff/seed$s
  rl=$(python3 -c "import json, sys; print(json.load(open(sys.argv[1]))['tested'].split()[0])" $run/metrics.json)
  for stage in ppo rlhf; do
    out=outputs/issue15/capped_pref/seed$s/$stage
    [ -f $out/metrics.json ] && continue
    if [ $stage = ppo ]; then ck=${PPO[$s]}/policy.pt; else ck=$run/$rl; fi
    ${PY:-.venv/bin/python} recipes/evaluate.py experiment=navidiff checkpoint=$ck seed=$s eval.test_preference=null \
      eval.speed_cap=deploy 'eval.humans=[10]' eval.render_episodes=[] threads=1 hydra.run.dir=$out
  done
done
