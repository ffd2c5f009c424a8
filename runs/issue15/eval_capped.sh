#!/usr/bin/env bash
# Issue 15 with the speed cap on both stages: experiment=navidiff's deploy-capped RLHF stage (its tested policy,
# outputs/issue14/capped/navidiff/seed<N>) against its PPO stage rebuilt with the cap (eval.speed_cap=deploy; the PPO
# stages were saved before speed_cap existed), at 10 humans, each of the 500 test episodes at its own drawn
# preference (eval.test_preference=null), as runs/issue15/eval_pref.sh. Out: outputs/issue15/capped_pref/seed<N>/{ppo,rlhf}.
# NAME=<experiment_name> (default navidiff): another run of runs/issue14/pipeline_grid.sh, e.g. NAME=nd_mirror_side2,
# against its own PPO stage (outputs/issue14/capped/<NAME>/seed<N>/pretrain, saved with the cap: no rebuild needed,
# the same flag is harmless); out: outputs/issue15/capped_pref/<NAME>/seed<N>/{ppo,rlhf} (navidiff: as above).
# TAG (appended to the output folder's run name) and EXTRA (more evaluate overrides) test the same policies otherwise, e.g.
#   NAME=nd_select TAG=_noselect EXTRA="eval.select=none" bash runs/issue15/eval_capped.sh   # the networks alone
# Run from the repository root; PY picks the interpreter.
cd "$(dirname "$0")/../.."
export WANDB_MODE=disabled
PPO=(outputs/issue14/nd_ppo_base/seed0 outputs/issue15/accept/navidiff/seed1/pretrain outputs/issue15/accept/navidiff/seed2/pretrain)
NAME=${NAME:-navidiff}
for s in ${SEEDS:-0 1 2}; do
  run=outputs/issue14/capped/$NAME/seed$s
  [ $NAME = navidiff ] && pre=${PPO[$s]} && base=outputs/issue15/capped_pref/seed$s
  [ $NAME = navidiff ] || { pre=$run/pretrain; base=outputs/issue15/capped_pref/$NAME${TAG:-}/seed$s; }
  rl=$(python3 -c "import json, sys; print(json.load(open(sys.argv[1]))['tested'].split()[0])" $run/metrics.json)
  for stage in ppo rlhf; do
    out=$base/$stage
    [ -f $out/metrics.json ] && continue
    if [ $stage = ppo ]; then ck=$pre/policy.pt; else ck=$run/$rl; fi
    # the PPO stage as the RLHF stage started it: with its canonical side swapped when the pipeline's habit step swapped it
    [ $stage = ppo ] && [ -f $pre/policy_habit.pt ] && ck=$pre/policy_habit.pt
    ${PY:-.venv/bin/python} recipes/evaluate.py experiment=navidiff checkpoint=$ck seed=$s eval.test_preference=null \
      eval.speed_cap=deploy 'eval.humans=[10]' eval.render_episodes=[] threads=1 ${EXTRA:-} hydra.run.dir=$out
  done
done
