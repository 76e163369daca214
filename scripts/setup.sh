#!/usr/bin/env bash
# Create (or reuse) .venv at the repository root with the pinned dependencies, build the
# nidm_msgs interface package into it and install nidm_ros, so that the ament index of the
# venv knows both packages. Safe to run repeatedly: unchanged parts are not reinstalled.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
stamps="$venv/.nidm-stamps"
log="$venv/setup.log"
python="${NIDM_PYTHON:-python3}"

step() { printf '[setup] %s\n' "$*"; }
fail() { echo "[setup] FAILED: $1 (last lines of $log follow)" >&2; tail -n 30 "$log" >&2; exit 1; }
hash_of() {  # content hash of the given files and folders that exist
  (cd "$root" && for p in "$@"; do if [ -e "$p" ]; then find "$p" -type f ! -path '*/build/*' ! -name '*.pyc'; fi; done \
    | sort | xargs -r sha1sum | sha1sum | cut -c1-40)
}

if [ ! -x "$venv/bin/python" ]; then
  step "creating $venv"
  "$python" -m venv "$venv"
fi
mkdir -p "$stamps"
: > "$log"
pip() { "$venv/bin/python" -m pip --disable-pip-version-check "$@" >>"$log" 2>&1; }

want=$(hash_of requirements.txt msg_defs/pyproject.toml msg_defs/build-requirements.txt)
if [ "$(cat "$stamps/deps" 2>/dev/null)" != "$want" ]; then
  step "installing pinned dependencies (first time: about a minute)"
  pip install -q -U 'pip==26.3' || fail "pip upgrade"
  pip install -q -r "$root/requirements.txt" || fail "dependencies"
  if [ -f "$root/msg_defs/build-requirements.txt" ]; then
    pip install -q -r "$root/msg_defs/build-requirements.txt" || fail "message build dependencies"
  fi
  echo "$want" > "$stamps/deps"
  rm -f "$stamps/msgs"
  rm -rf "$root/msg_defs/build"  # its CMake cache names the old build tools
fi

if [ -f "$root/msg_defs/pyproject.toml" ]; then
  want=$(hash_of msg_defs)
  if [ "$(cat "$stamps/msgs" 2>/dev/null)" != "$want" ]; then
    step "building the nidm_msgs interface package (first time: about a minute)"
    if ! pip install -q --no-build-isolation --no-deps "$root/msg_defs"; then
      # a build folder left by another venv or an interrupted build: retry once from scratch
      rm -rf "$root/msg_defs/build"
      pip install -q --no-build-isolation --no-deps "$root/msg_defs" || fail "nidm_msgs build"
    fi
    "$venv/bin/python" -c 'import nidm_msgs.msg' >>"$log" 2>&1 || fail "nidm_msgs import after build"
    echo "$want" > "$stamps/msgs"
  fi
fi

step "installing nidm_ros"
pip install -q --no-build-isolation --no-deps --force-reinstall "$root" || fail "nidm_ros install"
rm -rf "$root/build" "$root"/*.egg-info
# compile the world's and the rollout's kernels once into the installed package's numba cache, so that
# the first predictor does not spend ~15 s on it (cd /: the installed copy, not the checkout)
step "compiling the world and prediction kernels (first time: about a minute)"
# A reinstall leaves the cache files beside the new sources, and numba checks only each kernel's own
# file: a caller whose file did not change would keep the old callee compiled into it
# (nidm_ros/kernel_cache.py). Drop them whenever any kernel source changed, then compile.
(cd / && "$venv/bin/python" -c 'from nidm_ros.kernel_cache import purge_stale; purge_stale()
from nidm_ros.prediction.joint import warm_up; warm_up()') \
  >>"$log" 2>&1 || fail "prediction kernel compile"
step "ready: $venv"
