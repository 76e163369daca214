"""`nidm cross-world`: the models in SUMO beside the built-in world, on tiny sizes."""

import dataclasses
import json
from pathlib import Path
import shutil

import pytest

from nidm_ros.cli import main
from nidm_ros.sumo.cross_world import CrossWorldConfig, stored_builtin

MODELS = Path(__file__).resolve().parents[2] / 'models'
TINY = ['--models', 'mlp', 'nidm', '--no-idm-filter', '--seeds', '7', '--trajectories', '3', '--samples', '2',
        '--resamples', '50', '--workers', '1']


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    """One tiny run: the shipped checkpoints stand in for the SUMO-trained ones too."""
    folder = tmp_path_factory.mktemp('cross_world')
    (folder / 'sumo').mkdir()
    for name in ('mlp', 'nidm'):
        shutil.copy(MODELS / f'{name}.pt', folder / 'sumo' / f'{name}.pt')
    out = folder / 'docs' / 'results_sumo.md'
    code = main(['cross-world', *TINY, '--sumo-checkpoints', str(folder / 'sumo'), '--builtin-checkpoints',
                 str(MODELS), '--builtin-results', str(folder / 'none.json'), '--out', str(out)])
    return code, out, json.loads(out.with_suffix('.json').read_text())


def _headline(results, model):
    return results['groups']['closed_loop/default']['models'][model]['pooled']


def test_the_report_has_the_three_runs_their_tables_figures_and_verdict(run):
    code, out, result = run
    assert code == 0
    text = out.read_text()
    for heading in ('## SUMO-trained models in SUMO', '## Built-in-trained models in SUMO (the transfer)',
                    '### KL divergence', '### How good the samples are', '## The worlds side by side',
                    "## Where NIDM's bias helps, and where not", '- **Transfer:**'):
        assert heading in text
    for name in ('sumo_rwse_position', 'sumo_transfer_rwse_position', 'sumo_calibration_closed_loop'):
        assert (out.parent / 'figures' / f'{name}.png').stat().st_size > 1000
    assert set(result['runs']) == {'sumo_trained', 'transfer', 'builtin'}
    assert result['runs']['sumo_trained']['config']['world'] == 'sumo'
    assert result['runs']['builtin']['config']['world'] == 'builtin'


def test_the_anchor_is_sumos_truth_and_the_same_checkpoint_scores_the_same_in_the_same_world(run):
    _, _, result = run
    sumo, transfer = result['runs']['sumo_trained'], result['runs']['transfer']
    for results in (sumo, transfer, result['runs']['builtin']):
        assert max(_headline(results, 'simulator')['rwse_position']['estimate']) < 1e-6
    # the same file in both folders: the same numbers, and a different world gives different ones
    assert _headline(sumo, 'nidm')['rwse_position'] == _headline(transfer, 'nidm')['rwse_position']
    assert _headline(transfer, 'nidm')['rwse_position'] != _headline(result['runs']['builtin'], 'nidm')['rwse_position']


def test_stored_builtin_results_are_used_only_for_the_same_seeds_and_sizes(run, tmp_path):
    _, _, result = run
    stored = tmp_path / 'results.json'
    stored.write_text(json.dumps(result['runs']['builtin']))
    config = CrossWorldConfig(models=('mlp', 'nidm'), idm_filter=False, seeds=(7,), trajectories=3, samples=2,
                              builtin_results=str(stored))
    assert stored_builtin(config)['source'] == str(stored)
    assert stored_builtin(dataclasses.replace(config, seeds=(11,))) is None
    assert stored_builtin(dataclasses.replace(config, idm_filter=True)) is None  # it lacks the filter


@pytest.mark.parametrize('extra, words', [
    (['--sumo-checkpoints', '/nonexistent/sumo'], 'no checkpoint folder /nonexistent/sumo'),
    (['--seeds', '2021'], 'training seed'),
])
def test_bad_input_is_one_line_with_exit_code_2(extra, words, capsys):
    assert main(['cross-world', *TINY, *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1


def test_a_missing_checkpoint_is_one_line_with_exit_code_2(tmp_path, capsys):
    assert main(['cross-world', *TINY, '--sumo-checkpoints', str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert 'no checkpoint' in err and 'mlp.pt' in err and len(err.splitlines()) == 1
