#!/usr/bin/env bash
# Keeps the unfinished runs of table1_runs.sh and value_runs.sh across sessions: copies the resumable state of every run
# folder under outputs/table1_converged, outputs/issue16/*_ppo_crowdnav and the value runs ($VALUE_RUNS of paths.sh) that has a
# checkpoint.pt but no metrics.json yet (its files and its pretrain/ stage's: checkpoint.pt, policy_best.pt, policy.pt,
# config.yaml, train.csv, metrics.json, table.md, the RLHF stage's labels and reward model, ~4 MB a NaviDIFF run) into
# runs/issue16/parked/<run>, which is committed (runs/README.md: a run in progress keeps its checkpoint). A value run's
# checkpoint holds its 100k-row replay memory (7.5 MB CADRL at 10 humans, ~34 MB SARL / RGL): it is parked xz-compressed
# (checkpoint.pt.xz, about a third), and its demonstrations.pt is left out (a resumed run is past its imitation stage).
# A fresh clone gets them back with restore_records.sh, and the same table1_runs.sh / value_runs.sh job resumes each
# from its last checkpoint (every train.checkpoint_every iterations; the rows after it are dropped from train.csv).
# copy_records.sh deletes a run's parked copy once it has finished. Run from the repository root:
#   bash runs/issue16/park.sh
cd "$(dirname "$0")/../.."
source runs/issue16/paths.sh
shopt -s nullglob
for run in outputs/table1_converged/*/seed* outputs/issue16/*_ppo_crowdnav/seed* $VALUE_RUNS; do
  [ -f $run/metrics.json ] && continue
  [ -f $run/checkpoint.pt ] || [ -f $run/pretrain/checkpoint.pt ] || continue
  rel=$(record_of $run)
  dest=runs/issue16/parked/$rel
  rm -rf $dest
  mkdir -p $dest
  abs=$(cd $dest && pwd)
  (cd $run && find . -type f ! -path './.hydra/*' ! -name '*.log' ! -path '*/wandb/*' ! -name 'episodes.csv' \
    ! -name '*.png' ! -name '*.gif' ! -name 'demonstrations.pt' -exec cp --parents {} "$abs" \;)
  case " $(echo $VALUE_RUNS) " in *" $run "*) xz -T1 -6 -f $dest/checkpoint.pt ;; esac  # a value run's replay memory: a third of the size
  echo "parked $run -> $dest ($(du -sh $dest | cut -f1))"
done
