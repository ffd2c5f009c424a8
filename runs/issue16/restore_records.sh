#!/usr/bin/env bash
# The inverse of copy_records.sh: puts the committed records of finished runs (runs/issue16/<run>/seed<N>: config.yaml
# metrics.json table.md train.csv, a pretrain/ stage's too) back under outputs/ where a fresh clone has none, so that
# table1_runs.sh and value_runs.sh skip the runs already finished (they skip any run folder holding metrics.json) and
# table1_build.sh builds the tables and curves from every finished run. Run folders already under outputs/ are left
# as they are. A finished run's record holds no checkpoint: it can be tabulated, not resumed or re-evaluated. The
# unfinished runs parked by park.sh (runs/issue16/parked/<run>: their checkpoints, a value run's decompressed) are put back too, where outputs/ has
# neither their checkpoint nor a finished run, so that the same table1_runs.sh job resumes them. Run from the
# repository root:
#   bash runs/issue16/restore_records.sh
cd "$(dirname "$0")/../.."
source runs/issue16/paths.sh
shopt -s nullglob
for rec in runs/issue16/*/seed* runs/issue16/table1_converged/*/seed* runs/issue16/table1_converged_noselect/*/seed*; do  # finished
  [ -f $rec/metrics.json ] || continue
  out=$(output_of ${rec#runs/issue16/})
  [ -f $out/metrics.json ] && continue
  mkdir -p $out
  cp -r $rec/. $out/
  echo "restored $out"
done
for rec in runs/issue16/parked/*/seed* runs/issue16/parked/*/*/seed*; do
  [ -f $rec/checkpoint.pt ] || [ -f $rec/checkpoint.pt.xz ] || [ -f $rec/pretrain/checkpoint.pt ] || continue
  out=$(output_of ${rec#runs/issue16/parked/})
  [ -f $out/metrics.json ] || [ -f $out/checkpoint.pt ] || [ -f $out/pretrain/checkpoint.pt ] && continue
  mkdir -p $out
  cp -r $rec/. $out/
  [ -f $out/checkpoint.pt.xz ] && xz -d -f $out/checkpoint.pt.xz  # a value run's (park.sh compresses its memory)
  echo "restored $out (parked, resumable)"
done
