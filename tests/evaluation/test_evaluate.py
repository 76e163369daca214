"""The evaluation run: its jobs, its pooled numbers with intervals, and the report written from them."""

import json

import numpy as np
import pytest

from nidm_ros.configuration import ConfigError
from nidm_ros.evaluation import report
from nidm_ros.evaluation.evaluate import ANCHOR, evaluate, EvaluationConfig, plan_jobs, write_results

TINY = {'models': ('nidm', 'cvae'), 'seeds': (7, 11), 'scenarios': ('default',), 'trajectories': 20, 'samples': 4,
        'service_episodes': 4, 'service_stride': 30, 'resamples': 200, 'workers': 1}


def test_the_training_seed_and_unknown_names_are_refused():
    with pytest.raises(ConfigError, match='training seed'):
        EvaluationConfig(seeds=(7, 2021))
    with pytest.raises(ConfigError, match='unknown model'):
        EvaluationConfig(models=('nidm', 'oracle'))
    with pytest.raises(ConfigError, match='unknown scenario'):
        EvaluationConfig(scenarios=('rain',))


@pytest.mark.parametrize('argv, words', [
    (['--seeds', '-3'], 'seeds must be >= 0'),
    (['--resamples', '0'], 'resamples >= 1'),
    (['--service-episodes', '0'], 'service_episodes >= 1'),
    (['--service-stride', '0'], 'service_stride >= 1'),
    (['--models', 'nidm', '--set', 'nope=1'], "unknown configuration key 'nope'"),
])
def test_seeds_and_sizes_no_run_can_use_are_a_one_line_error_before_any_job(argv, words, tmp_path, capsys):
    from nidm_ros.cli import main
    assert main(['evaluate', '--out', str(tmp_path / 'results.md'), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith('nidm evaluate: error:') and words in err and 'Traceback' not in err  # before any bar
    assert not (tmp_path / 'results.md').exists()


def test_every_protocol_seed_and_model_is_a_job_and_the_anchor_runs_the_closed_loops():
    jobs = plan_jobs(EvaluationConfig(**{**TINY, 'scenarios': ('default', 'dense')}))
    closed = {(j.scenario, j.seed, j.model) for j in jobs if j.protocol == 'closed_loop'}
    assert closed == {(s, seed, m) for s in ('default', 'dense') for seed in (7, 11) for m in ('nidm', 'cvae', ANCHOR)}
    assert {j.scenario for j in jobs if j.protocol != 'closed_loop'} == {'default'}
    assert not any(j.model == ANCHOR for j in jobs if j.protocol.startswith('service'))


@pytest.fixture(scope='module')
def results():
    return evaluate(EvaluationConfig(**TINY), progress=False)


def test_the_anchor_scores_zero_and_the_models_do_not(results):
    anchor = results['groups']['closed_loop/default']['models'][ANCHOR]['pooled']
    assert np.max(anchor['rwse_position']['estimate']) == 0.0 and anchor['collisions']['count'] == 0
    nidm = results['groups']['closed_loop/default']['models']['nidm']['pooled']
    assert nidm['drivers'] == 40 and nidm['rollouts'] == 160  # two seeds of 20 drivers, 4 traces each
    low, estimate, high = (np.asarray(nidm['rwse_position'][k])[49] for k in ('low', 'estimate', 'high'))
    assert 0.0 < low <= estimate <= high


def test_per_seed_numbers_sit_beside_the_pooled_ones(results):
    per_seed = results['groups']['closed_loop/default']['models']['nidm']['per_seed']
    assert set(per_seed) == {'7', '11'}
    assert sum(s['rollouts'] for s in per_seed.values()) == 160


def test_the_service_protocol_is_scored_before_and_after_the_merge(results):
    service = results['groups']['service/default']['models']['nidm']
    assert set(service['subsets']) == {'merge_pending', 'after_merge', 'merged_car'}
    assert service['pooled']['times_s'] == [1.0, 3.0, 5.0]  # its horizon is 5 s
    assert 'nidm_vs_cvae' in results['groups']['service/default']['comparisons']


def test_the_report_is_written_from_the_results_alone(results, tmp_path):
    config = EvaluationConfig(**TINY)
    written = write_results(json.loads(json.dumps(results, default=float)), config, tmp_path / 'results.md',
                            'nidm evaluate --tiny', tmp_path / 'figures')
    text = (tmp_path / 'results.md').read_text()
    assert '## Goals' in text and 'nidm evaluate --tiny' in text
    assert json.loads((tmp_path / 'results.json').read_text())['groups']['closed_loop/default']
    assert all(p.exists() for p in written)
    assert {'rwse_position', 'calibration_closed_loop', 'calibration_service'} <= {p.stem for p in written}
    goals = report.goals(results)
    assert goals and all(isinstance(met, bool) for _, _, met in goals)


def test_the_timing_table_has_a_fixed_order_whatever_order_the_jobs_ended_in():
    def results(groups):
        return {'groups': {g: {'models': {m: {'wall_s': 1.0} for m in models}} for g, models in groups}}

    ended = results([('service/default', ['nidm', 'mlp']), ('closed_loop/dense', ['idm_filter', 'cvae', 'simulator'])])
    other = results([('closed_loop/dense', ['simulator', 'cvae', 'idm_filter']), ('service/default', ['mlp', 'nidm'])])
    assert report.timing_section(ended) == report.timing_section(other)
    rows = [line.split(' | ')[:2] for line in report.timing_section(ended) if line.startswith('| closed_loop')]
    assert [model for _, model in rows] == [report.NAMES[m] for m in ('cvae', 'idm_filter', 'simulator')]


def test_a_report_that_cannot_be_written_is_refused_before_any_job(tmp_path, capsys):
    from nidm_ros.cli import main
    taken = tmp_path / 'taken'
    taken.write_text('mine')
    for out, words in ((taken / 'results.md', 'is not a folder'), (tmp_path, 'is a folder')):
        assert main(['evaluate', '--models', 'mlp', '--seeds', '5', '--out', str(out)]) == 2
        err = capsys.readouterr().err
        assert words in err and 'Traceback' not in err and 'job/s' not in err, err
    assert taken.read_text() == 'mine'
