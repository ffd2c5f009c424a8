#!/usr/bin/env bash
# Copies the record files (config.yaml metrics.json table.md train.csv; a pretrain/ stage's too) of every finished run
# of the converged Table I (outputs/table1_converged, outputs/table1_converged_noselect, the value runs ($VALUE_RUNS of paths.sh),
# and CrowdNav's setting: outputs/issue16/*_ppo_crowdnav, orca_crowdnav)
# into runs/issue16/, the same relative paths; existing records are refreshed, and a finished run's parked copy
# (park.sh: runs/issue16/parked/<run>, its checkpoints) is deleted. Run from the repository root.
cd "$(dirname "$0")/../.."
source runs/issue16/paths.sh
shopt -s nullglob
for run in outputs/table1_converged/*/seed* outputs/table1_converged_noselect/*/seed* $VALUE_RUNS \
    outputs/issue16/*_ppo_crowdnav/seed* outputs/issue16/orca_crowdnav/seed*; do
  [ -f $run/metrics.json ] || continue
  rel=$(record_of $run)
  for dir in $run $run/pretrain; do
    [ -f $dir/metrics.json ] || continue
    dest=runs/issue16/$rel${dir#$run}
    mkdir -p $dest
    for f in config.yaml metrics.json table.md train.csv; do [ -f $dir/$f ] && cp $dir/$f $dest/; done
  done
  if [ -d runs/issue16/parked/$rel ]; then rm -rf runs/issue16/parked/$rel; echo "finished: deleted runs/issue16/parked/$rel"; fi
done
