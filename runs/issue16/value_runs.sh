#!/usr/bin/env bash
# Issue 16: CADRL, SARL and RGL trained as CrowdNav trains them (experiment=<method>_value: imitation of ORCA, then deep
# V-learning over CrowdNav's 10000 episodes). CADRL and SARL with Monte-Carlo targets and stored timeouts
# (algo.rl_target=mc algo.store_timeouts=true: CrowdNav's TD targets collapse them, docs/baselines.md § TD or
# Monte-Carlo targets), run <method>_value_mc_to; RGL with the TD targets of RGL's code (algo.rl_target=td
# algo.store_timeouts=false, beside its Adam and 1000-episode target update), run rgl_value_td: Monte-Carlo targets with
# Adam collapse it (docs/baselines.md § RGL's targets). In the two settings of the issue:
#   crowdnav: env=crowdnav, 5 humans (CrowdNav's setting), tested at 5 humans   -> outputs/issue16/<run>_crowdnav/seed<N>
#   navistar: the experiment's env (NaviSTAR's, 10 humans), tested at 5 / 10 / 15 -> outputs/issue16/<run>/seed<N>
# JOBS="method:setting:seed ..." runs one after the other (start two instances with disjoint JOBS for two cores), e.g.
#   JOBS="sarl:crowdnav:1 cadrl:crowdnav:0" bash runs/issue16/value_runs.sh
# A run that is stopped resumes from its last checkpoint (every 8 iterations) when its job is given again; a finished
# run (metrics.json) is skipped. Run from the repository root; PY / PYTHONPATH pick the interpreter and the code.
cd "$(dirname "$0")/../.."
export WANDB_MODE=offline
PY=${PY:-.venv/bin/python}
for job in $JOBS; do
  IFS=: read -r method setting seed <<< "$job"
  case $method in
    cadrl|sarl) name=${method}_value_mc_to; targets=(algo.rl_target=mc algo.store_timeouts=true) ;;
    rgl) name=rgl_value_td; targets=(algo.rl_target=td algo.store_timeouts=false) ;;
    *) echo "value_runs.sh: method=$method in job $job: must be cadrl, sarl or rgl" >&2; exit 2 ;;
  esac
  case $setting in
    crowdnav) name=${name}_crowdnav; over=(env=crowdnav env.num_humans=5 'eval.humans=[5]') ;;
    navistar) over=() ;;
    *) echo "value_runs.sh: setting=$setting in job $job: must be crowdnav or navistar" >&2; exit 2 ;;
  esac
  [ -f outputs/issue16/$name/seed$seed/metrics.json ] && continue
  $PY recipes/train.py experiment=${method}_value "${over[@]}" "${targets[@]}" \
    experiment_name=$name output_dir=outputs/issue16 train.progress=false threads=1 seed=$seed
done
