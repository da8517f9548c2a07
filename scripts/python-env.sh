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
  if python3 -m venv "$venv" >&2 2>/dev/null; then
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -e "$root/python/muv_follower" >&2
  else
    # A python3 without its venv module (Debian's python3 without python3-venv): the packages
    # into a directory of their own, and a python that finds them there.
    rm -rf "$venv"; mkdir -p "$venv/bin"
    python3 -m pip install --quiet --disable-pip-version-check --target "$venv/site" \
      "iceoryx2==0.10.0" "numpy>=1.24" >&2
    printf '#!/bin/sh\nPYTHONPATH="%s:%s${PYTHONPATH:+:$PYTHONPATH}" exec python3 "$@"\n' \
      "$venv/site" "$root/python/muv_follower" > "$venv/bin/python"
    chmod +x "$venv/bin/python"
  fi
  touch "$stamp"
fi
echo "$venv/bin/python"
