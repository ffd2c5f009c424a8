#!/usr/bin/env bash
# Issue 14: NaviDIFF's full pipeline (experiment=navidiff: PPO stage 200k frames, then RLHF on PPO 64k frames) with
# optional overrides, then the Table P grid (10 humans, 500 test episodes per point) of the policy its run tested
# (metrics.json "tested": policy_best.pt or policy.pt) and of its PPO stage (PRETRAIN_GRID=0 skips that one). JOBS="name:seed:overrides ..."
# (overrides comma-separated; name = experiment_name), e.g.
#   JOBS="navidiff:0 navidiff:1 navidiff:2 navidiff_mirror:0:model.actor.side_mirror=true" bash runs/issue14/pipeline_grid.sh
# The RLHF stage alone from an existing PPO stage (the same training as the full pipeline's; no PPO-stage grid then):
#   JOBS="navidiff:1:pretrain=null,algo.init_from=outputs/issue15/accept/navidiff/seed1/pretrain/checkpoint.pt" ...
# SEP sets the overrides' separator (default ","; SEP=";" for a list value such as
#   JOBS="d08:0:model.actor.side_mirror=true;env.preference.social_distance_range=[0.2,0.8]" SEP=";").
# Records: outputs/issue14/capped/<name>/seed<N> (training), outputs/issue14/table_p_capped/<name>/seed<N>[/pretrain]
# (grids). Run from the repository root; PY / PYTHONPATH pick the interpreter and the code (a snapshot worktree).
cd "$(dirname "$0")/../.."
export WANDB_MODE=offline
PY=${PY:-.venv/bin/python}
P="recipes/evaluate.py eval.preferences=grid eval.humans=[10] eval.render_episodes=[] threads=1"
for job in $JOBS; do
  IFS=: read -r name seed over <<< "$job"
  run=outputs/issue14/capped/$name/seed$seed
  grid=outputs/issue14/table_p_capped/$name/seed$seed
  [ -f $run/metrics.json ] || $PY recipes/train.py experiment=navidiff seed=$seed experiment_name=$name \
    output_dir=outputs/issue14/capped train.progress=false threads=1 ${over//${SEP:-,}/ }
  [ -f $run/metrics.json ] || continue  # stopped before the end: the same command resumes it
  tested=$($PY -c "import json, sys; print(json.load(open(sys.argv[1]))['tested'].split()[0])" $run/metrics.json)
  [ -f $grid/preferences.json ] || WANDB_MODE=disabled $PY $P checkpoint=$run/$tested seed=$seed hydra.run.dir=$grid
  [ "${PRETRAIN_GRID:-1}" = 1 ] && [ -f $run/pretrain/policy.pt ] && [ ! -f $grid/pretrain/preferences.json ] && WANDB_MODE=disabled $PY $P checkpoint=$run/pretrain/policy.pt seed=$seed \
    hydra.run.dir=$grid/pretrain
done
