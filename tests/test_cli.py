"""The `nidm` entry point: what a person at the terminal sees when they stop a command."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

REPOSITORY = Path(__file__).resolve().parents[1]


def test_ctrl_c_twice_ends_a_command_with_one_line_and_exit_130_without_a_traceback(tmp_path):
    command = [str(Path(sys.executable).with_name('nidm')), 'simulate', '--episodes', '100000000']  # as a user runs it
    env = dict(os.environ, PYTHONPATH=str(REPOSITORY), PYTHONUNBUFFERED='1')
    with subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True) as process:
        deadline = time.monotonic() + 60
        assert process.stdout is not None
        process.stdout.readline()  # the first episode's line: the command is simulating
        assert time.monotonic() < deadline
        process.send_signal(signal.SIGINT)
        time.sleep(0.05)
        process.send_signal(signal.SIGINT)  # impatient: the second one arrives while the first is being handled
        _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert 'nidm simulate: interrupted' in err and 'Traceback' not in err, err
