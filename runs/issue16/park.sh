#!/usr/bin/env bash
# Keeps the unfinished PPO / NaviDIFF runs of table1_runs.sh across sessions: copies the resumable state of every run
# folder under outputs/table1_converged and outputs/issue16/*_ppo_crowdnav that has a checkpoint.pt but no metrics.json
# yet (its files and its pretrain/ stage's: checkpoint.pt, policy_best.pt, policy.pt, config.yaml, train.csv, metrics.json,
# table.md, the RLHF stage's labels and reward model, ~4 MB a NaviDIFF run) into runs/issue16/parked/<run>, which is
# committed (runs/README.md: a run in progress keeps its checkpoint). A fresh clone gets them back with
# restore_records.sh, and the same table1_runs.sh job resumes each from its last checkpoint (every train.checkpoint_every
# iterations; the rows after it are dropped from train.csv). copy_records.sh deletes a run's parked copy once it has
# finished. Value runs (value_runs.sh) are not parked: their checkpoint holds the 100k-row replay memory (tens of MB),
# so a value run has to finish within the session that starts it. Run from the repository root:
#   bash runs/issue16/park.sh
cd "$(dirname "$0")/../.."
shopt -s nullglob
for run in outputs/table1_converged/*/seed* outputs/issue16/*_ppo_crowdnav/seed*; do
  [ -f $run/metrics.json ] && continue
  [ -f $run/checkpoint.pt ] || [ -f $run/pretrain/checkpoint.pt ] || continue
  rel=${run#outputs/}; rel=${rel#issue16/}
  dest=runs/issue16/parked/$rel
  rm -rf $dest
  mkdir -p $dest
  abs=$(cd $dest && pwd)
  (cd $run && find . -type f ! -path './.hydra/*' ! -name '*.log' ! -path '*/wandb/*' ! -name 'episodes.csv' \
    ! -name '*.png' ! -name '*.gif' -exec cp --parents {} "$abs" \;)
  echo "parked $run -> $dest ($(du -sh $dest | cut -f1))"
done
