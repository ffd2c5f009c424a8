#!/usr/bin/env bash
# Issue 16 scope 6: builds the converged Table I from the runs of runs/issue16/table1_runs.sh (PPO rows, NaviDIFF)
# and runs/issue16/value_runs.sh (value-learned CADRL / SARL / RGL), after evaluating the rows that need no training
# (ORCA with the env's margin, ORCA with CrowdNav's margin 0, social force; deterministic, so one run each; skipped
# when their metrics.json exists). --partial: run folders without metrics.json yet are left out, so the table can be
# built while the sweep is still running. Run from the repository root; PY picks the interpreter.
#   bash runs/issue16/table1_build.sh
# Out: outputs/table1_converged/{table.md,table_paper.md,fig3.png,curves.png,curves.csv} (NaviSTAR's setting: trained
# at 10 humans, tested at 5 / 10 / 15; table_paper.md: each row beside the paper's Table I) and
# outputs/issue16/table_crowdnav.md (CrowdNav's setting, env=crowdnav, 5 humans: another env, so another table: its
# ORCA robot, the PPO rows of table1_runs.sh's :crowdnav jobs and the value rows).
cd "$(dirname "$0")/../.."
source runs/issue16/paths.sh
export WANDB_MODE=offline
PY=${PY:-.venv/bin/python}
OUT=outputs/table1_converged
evaluate() {  # name, overrides...: one evaluation-only row into $OUT/<name>/seed0
  local name=$1; shift
  [ -f $OUT/$name/seed0/metrics.json ] && return
  $PY recipes/evaluate.py "$@" 'eval.render_episodes=[]' threads=1 hydra.run.dir=$OUT/$name/seed0
}
evaluate orca policy=orca
evaluate orca_margin0 policy=orca policy.safety_space=0.0
evaluate social_force policy=social_force
shopt -s nullglob
# NaviDIFF's networks alone (eval.select=none: no preference selection, no contact filter), each finished seed's tested
# policy on the same test episodes (the row navidiff_noselect, after navidiff's)
for run in $OUT/navidiff/seed*; do
  [ -f $run/metrics.json ] || continue
  seed=${run##*seed}; out=outputs/table1_converged_noselect/navidiff/seed$seed
  [ -f $out/metrics.json ] && continue
  tested=$($PY -c "import json, sys; print(json.load(open(sys.argv[1]))['tested'].split()[0])" $run/metrics.json)
  $PY recipes/evaluate.py experiment=navidiff checkpoint=$run/$tested seed=$seed eval.select=none \
    'eval.render_episodes=[]' threads=1 hydra.run.dir=$out
done
$PY recipes/table.py $OUT/*/seed* $OUT/navidiff/seed*/pretrain outputs/table1_converged_noselect/navidiff/seed* \
  $VALUE_RUNS_NAVISTAR --partial \
  --out $OUT/table.md --chart $OUT/fig3.png --paper $OUT/table_paper.md
trained=()
for run in $OUT/*/seed* $VALUE_RUNS_NAVISTAR; do  # finished trained runs only
  [ -f $run/train.csv ] && [ -f $run/metrics.json ] && trained+=("$run")
done
$PY recipes/curves.py "${trained[@]}" --out $OUT/curves.png
# CrowdNav's setting (env=crowdnav, 5 humans, tested at 5): its ORCA robot (margin 0, the env's), the PPO rows
# (table1_runs.sh jobs method:seed:crowdnav) and the value rows
name=orca_crowdnav; out=outputs/issue16/$name/seed0
[ -f $out/metrics.json ] || $PY recipes/evaluate.py policy=orca env=crowdnav env.num_humans=5 'eval.humans=[5]' \
  'eval.render_episodes=[]' threads=1 hydra.run.dir=$out
runs=(outputs/issue16/orca_crowdnav/seed0 outputs/issue16/*_ppo_crowdnav/seed* $VALUE_RUNS_CROWDNAV)
$PY recipes/table.py "${runs[@]}" --partial --out outputs/issue16/table_crowdnav.md
