#!/usr/bin/env bash
# Run every linter the tests run (tests/test_lint.py), with their output:
# ruff, mypy on the package, and ament's flake8 and pep257 checks as a colcon test of a ROS 2 package runs them.
set -uo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
py=.venv/bin/python
paths=(nidm_ros tests launch bench scripts/idm_filter.py setup.py)
rc=0
$py -m ruff check "${paths[@]}" || rc=1
$py -m mypy || rc=1
.venv/bin/ament_flake8 --config setup.cfg "${paths[@]}" > /tmp/nidm-flake8.$$ 2>&1 || { tail -n 40 /tmp/nidm-flake8.$$; rc=1; }
.venv/bin/ament_pep257 "${paths[@]}" > /tmp/nidm-pep257.$$ 2>&1 || { grep -v '^checking' /tmp/nidm-pep257.$$ | tail -n 40; rc=1; }
rm -f /tmp/nidm-flake8.$$ /tmp/nidm-pep257.$$
exit $rc
