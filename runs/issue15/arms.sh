#!/usr/bin/env bash
# Issue 15 scope 4 on experiment=navidiff as it is: from the PPO stage of a pipeline run of runs/issue14/pipeline_grid.sh
# (NAME), the same RLHF stage on the env reward (env) and on the teachers' true reward (oracle), i.e. without labels;
# the learned-reward arm is the pipeline run itself. An arm that is not an algo.learned_reward value is a B-Pref teacher
# (mistake, noisy, skip, myopic, equal: scope 5), the stage otherwise as the pipeline's. The stage starts from the PPO stage's checkpoint with the canonical
# side the pipeline's habit step chose (pretrain/side_habit.json). OVER: the pipeline run's RLHF overrides (space
# separated), e.g. OVER="algo.lr=1e-4 algo.total_frames=128000". Runs: outputs/issue14/capped/<NAME>_<arm>/seed<N>, each with
# a `pretrain` link to the pipeline run's PPO stage, so that NAME=<NAME>_<arm> bash runs/issue15/eval_capped.sh and
# runs/issue15/capped_table.py read them as pipeline runs. RUN: the arms' name prefix instead of NAME (e.g. the learned arm
# was itself NAME's PPO stage fine-tuned with OVER: RUN=<that run> NAME=<pipeline run>). JOBS="arm:seed ..." run in order;
# run from the repository root.
cd "$(dirname "$0")/../.."
export WANDB_MODE=offline
PY=${PY:-.venv/bin/python}
for job in ${JOBS:-env:0 oracle:0 env:1 oracle:1 env:2 oracle:2}; do
  arm=${job%%:*} s=${job##*:}
  pre=outputs/issue14/capped/$NAME/seed$s/pretrain
  run=outputs/issue14/capped/${RUN:-$NAME}_$arm/seed$s
  [ -f $pre/side_habit.json ] || { echo "$pre/side_habit.json: no habit step record (run the pipeline first)"; exit 1; }
  side=$($PY -c "import json, sys; print(int(json.load(open(sys.argv[1]))['canonical_side']))" $pre/side_habit.json)
  case $arm in env|oracle|all|social|residual) arg=algo.learned_reward=$arm ;; *) arg=algo.teacher=$arm ;; esac
  mkdir -p $run && ln -sfn "$(realpath $pre)" $run/pretrain
  [ -f $run/metrics.json ] || $PY recipes/train.py experiment=navidiff seed=$s pretrain=null algo.init_from=$pre/checkpoint.pt \
    model.actor.canonical_side=$side $arg $OVER experiment_name=${RUN:-$NAME}_$arm \
    output_dir=outputs/issue14/capped train.progress=false threads=1
done
