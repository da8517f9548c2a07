# Sourced by the benchmark scripts: `cells DIR` sets C[column] to each cell of what
# `muv report --runtime` prints of the run in DIR (its text form: a header line and the run's
# line; `-` for no value, several values comma-separated). Needs $MUV.
declare -A C
cells() {
  local head vals i
  { read -r -a head && read -r -a vals; } < <("$MUV" report --runtime "$1")
  C=()
  for i in "${!head[@]}"; do C[${head[i]}]=${vals[i]}; done
}
