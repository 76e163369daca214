#!/usr/bin/env bash
# The main job: set up .venv (if needed) and run the demo pipeline on the shipped model.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"
. "$root/scripts/env.sh"
cd "$root"
exec nidm demo "$@"
