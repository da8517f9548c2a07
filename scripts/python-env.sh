#!/usr/bin/env bash
# The Python environment of muv's Python followers: a virtual environment under target/python
# with muv_follower (python/muv_follower, which brings iceoryx2==0.10.0 and numpy) installed from
# the checkout. Prints the environment's python; made once, then reused. The tests call it.
#
#   scripts/python-env.sh            # -> target/python/bin/python
#   muv run topology/helix.toml --follower-cmd 2="$(scripts/python-env.sh) examples/python/pd_consensus.py"
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="${MUV_PYTHON_ENV:-$root/target/python}"
stamp="$venv/.muv-follower-installed"
exec 9>"$root/target/.python-env.lock" 2>/dev/null || { mkdir -p "$root/target"; exec 9>"$root/target/.python-env.lock"; }
flock 9
if [ ! -e "$stamp" ] || [ "$root/python/muv_follower/pyproject.toml" -nt "$stamp" ]; then
  python3 -m venv "$venv" >&2
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -e "$root/python/muv_follower" >&2
  touch "$stamp"
fi
echo "$venv/bin/python"
