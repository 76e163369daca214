"""The `nidm` entry point: what a person at the terminal sees when they stop a command."""

import signal

import pytest

from nidm_ros.cli import main
import nidm_ros.commands.simulate as simulate_command


@pytest.fixture
def sigint_restored():
    """Put the test process's SIGINT handler back after a test that lets main() change it."""
    handler = signal.getsignal(signal.SIGINT)
    yield
    signal.signal(signal.SIGINT, handler)


def test_an_interrupted_command_ends_with_one_line_and_exit_130_and_ignores_a_second_ctrl_c(
        monkeypatch, capsys, sigint_restored):
    def interrupted(args):
        raise KeyboardInterrupt  # Ctrl-C in the middle of the work

    monkeypatch.setattr(simulate_command, 'run', interrupted)
    assert main(['simulate', '--episodes', '3']) == 130
    assert capsys.readouterr().err == 'nidm simulate: interrupted\n'
    # an impatient second Ctrl-C now finds SIGINT ignored: it cannot break into the message with a traceback
    assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
