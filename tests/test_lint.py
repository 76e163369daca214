"""
Run the code checks a ROS 2 Python package carries as tests: ament_flake8, ament_pep257, ruff and mypy.

The same paths and configuration as `scripts/lint.sh`: ament's flake8 plugins and ignores from setup.cfg's
[flake8] (120 columns), ament's pep257 convention, ruff and mypy from pyproject.toml.
"""

from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
PATHS = ['nidm_ros', 'tests', 'launch', 'bench', 'scripts/idm_filter.py', 'setup.py']


def _run(*command: str) -> subprocess.CompletedProcess:
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)


@pytest.mark.linter
def test_flake8():
    from ament_flake8.main import main_with_errors
    rc, errors = main_with_errors(argv=['--config', str(ROOT / 'setup.cfg'), *[str(ROOT / p) for p in PATHS]])
    assert rc == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(errors[:40])


@pytest.mark.linter
def test_pep257():
    from ament_pep257.main import main
    assert main(argv=[str(ROOT / p) for p in PATHS]) == 0, 'pep257 errors (above)'


@pytest.mark.linter
def test_ruff():
    ruff = shutil.which('ruff', path=str(Path(sys.executable).parent)) or 'ruff'
    result = _run(ruff, 'check', *PATHS)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]


@pytest.mark.linter
def test_mypy():
    result = _run(sys.executable, '-m', 'mypy')
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
