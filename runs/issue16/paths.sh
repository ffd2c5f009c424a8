# Sourced by copy_records.sh, park.sh and restore_records.sh: where a run folder of issue 16 under outputs/ keeps its
# committed copy, relative to runs/issue16/ (finished runs) or runs/issue16/parked/ (unfinished ones), and back:
#   outputs/issue16/<name>/seed<N>            <-> <name>/seed<N>
#   outputs/table1_converged[_noselect]/...   <-> table1_converged[_noselect]/...
record_of() { local rel=${1#outputs/}; echo "${rel#issue16/}"; }
output_of() {
  case $1 in
    table1_converged/*|table1_converged_noselect/*) echo "outputs/$1" ;;
    *) echo "outputs/issue16/$1" ;;
  esac
}
# The value-learned runs of value_runs.sh (CADRL / SARL with Monte-Carlo targets, RGL with TD), both settings; expanded
# unquoted (for run in $VALUE_RUNS) so that the globs apply
# (NaviSTAR's setting, 10 humans: Table I; CrowdNav's, 5 humans: table_crowdnav.md)
VALUE_RUNS_NAVISTAR="outputs/issue16/*_value_mc_to/seed* outputs/issue16/rgl_value_td/seed*"
VALUE_RUNS_CROWDNAV="outputs/issue16/*_value_mc_to_crowdnav/seed* outputs/issue16/rgl_value_td_crowdnav/seed*"
VALUE_RUNS="$VALUE_RUNS_NAVISTAR $VALUE_RUNS_CROWDNAV"
