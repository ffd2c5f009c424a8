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
