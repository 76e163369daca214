"""`nidm demo`, the README's main job: the pipeline over DDS on the shipped NIDM, then the analysis."""

import os
from pathlib import Path
import random
import subprocess
import sys

import pytest

REPOSITORY = Path(__file__).resolve().parents[2]


def nidm(*arguments: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """`nidm ...` as scripts/demo.sh runs it: the venv's console script, discovery kept on localhost."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(random.SystemRandom().randint(101, 200)),
               PYTHONPATH=str(REPOSITORY) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    command = [str(Path(sys.executable).with_name('nidm')), *arguments]
    return subprocess.run(command, cwd=REPOSITORY, env=env, capture_output=True, text=True, timeout=timeout)


def test_demo_records_every_step_and_reports_the_rwse_of_the_shipped_model(tmp_path):
    out = tmp_path / 'demo'
    # 2x real time: the test is that the pipeline works end to end, not how fast a slow machine predicts (at 20x
    # the predictor dropped all but 6 of the 40 scenes on a machine at 23 GFLOP/s, the code of stop 20 as well)
    done = nidm('demo', '--episodes', '1', '--steps', '40', '--rate', '2', '--samples', '4', '--out', str(out))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert 'Traceback' not in done.stdout + done.stderr
    for node in ('evaluator', 'predictor', 'simulator'):
        assert f'started {node}' in done.stdout
    logs = {p.name.split('_')[0]: p.read_text() for p in (out / 'logs').iterdir()}
    assert set(logs) == {'evaluator', 'predictor', 'simulator'}

    from nidm_ros.evaluation.recording import load_recording

    recording = load_recording(out / 'bag')
    # the simulator waited for the predictor and the evaluator: every step is in the bag, from the first
    assert not recording.truncated and not recording.problems
    assert len(recording.scenes) == len(recording.truths) == 40, (len(recording.scenes), len(recording.truths))
    predictions = recording.predictions.get('/nidm/predictions', [])
    assert 10 <= len(predictions) <= 40, len(predictions)  # after its history, one per scene it keeps up with
    # the analysis ran on that bag and printed what it measured
    assert 'RWSE at 1 s: position' in done.stdout
    assert (out / 'analysis').is_dir() and any((out / 'analysis').iterdir())


@pytest.mark.parametrize(('arguments', 'words'), [
    (['--episodes', '0'], 'must be positive'),
    (['--rate', '-1'], 'must be positive'),
    (['--model', 'no_such_model'], 'no_such_model'),
    (['--checkpoint', '/nonexistent/model.pt'], '/nonexistent/model.pt'),
    (['--world', 'mars'], "unknown world 'mars'; known: builtin, sumo"),
])
def test_bad_input_is_one_line_and_exit_2_before_any_node_starts(tmp_path, arguments, words):
    done = nidm('demo', *arguments, '--out', str(tmp_path / 'demo'), timeout=120)
    assert done.returncode == 2, done.stdout + done.stderr
    assert words in done.stderr and 'Traceback' not in done.stderr, done.stderr
    assert 'started' not in done.stdout


def test_an_existing_bag_is_never_replaced_without_overwrite(tmp_path):
    bag = tmp_path / 'my_drive'
    bag.mkdir()
    (bag / 'metadata.yaml').write_text('kept')
    done = nidm('demo', '--bag', str(bag), '--out', str(tmp_path / 'demo'), timeout=120)
    assert done.returncode == 2 and 'pass --overwrite to replace it' in done.stderr, done.stdout + done.stderr
    assert 'started' not in done.stdout and (bag / 'metadata.yaml').read_text() == 'kept'
