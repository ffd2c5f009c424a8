#!/usr/bin/env bash
# Issue 16 scope 6: the converged Table I's trained rows, one budget per family read from the learning curves
# (docs/training.md § Learning curves): the PPO rows at experiment=navistar's 400k frames (its default; cadrl, sarl,
# rgl, dsrnn, navistar_ph and navistar_diff inherit it), NaviDIFF's PPO stage at 700k frames (pretrain.total_frames;
# the lr annealed over them) before its default RLHF stage. ORCA and social force need no training (sweep=table1 or
# recipes/evaluate.py); the value-learned rows come from runs/issue16/value_runs.sh.
# JOBS="method:seed[:crowdnav] ..." runs one after the other (two instances with disjoint JOBS for two cores), e.g.
#   JOBS="navistar:0 navistar:1 navidiff:0 sarl:0:crowdnav" bash runs/issue16/table1_runs.sh
# Out: outputs/table1_converged/<method>/seed<N>. A job ending in :crowdnav trains the same experiment at CrowdNav's
# setting instead (env=crowdnav, 5 humans, tested at 5; the PPO rows beside the value rows of value_runs.sh there) into
# outputs/issue16/<method>_ppo_crowdnav/seed<N>. A stopped run resumes from its checkpoint when its job is given
# again; a finished one (metrics.json) is skipped. Then
#   python recipes/table.py outputs/table1_converged/*/seed* --out outputs/table1_converged/table.md --chart outputs/table1_converged/fig3.png
#   python recipes/curves.py outputs/table1_converged/*/seed*
# Run from the repository root; PY / PYTHONPATH pick the interpreter and the code (a snapshot worktree).
cd "$(dirname "$0")/../.."
export WANDB_MODE=offline
PY=${PY:-.venv/bin/python}
METHODS="cadrl sarl rgl dsrnn navistar navistar_ph navistar_diff navidiff"
for job in $JOBS; do
  IFS=: read -r method seed setting <<< "$job"
  case " $METHODS " in
    *" $method "*) ;;
    *) echo "table1_runs.sh: method=$method in job $job: must be one of $METHODS" >&2; exit 2 ;;
  esac
  over=()
  [ "$method" = navidiff ] && over=(pretrain.total_frames=700000)
  case $setting in
    "") out=outputs/table1_converged; name=$method ;;
    crowdnav) out=outputs/issue16; name=${method}_ppo_crowdnav
      over+=(env=crowdnav env.num_humans=5 'eval.humans=[5]' experiment_name=$name) ;;
    *) echo "table1_runs.sh: setting=$setting in job $job: must be empty or crowdnav" >&2; exit 2 ;;
  esac
  [ -f $out/$name/seed$seed/metrics.json ] && continue
  $PY recipes/train.py experiment=$method seed=$seed "${over[@]}" output_dir=$out train.progress=false threads=1
done
