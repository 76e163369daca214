"""`nidm simulate` and `nidm dataset`: bounded memory or a refusal naming the limit; output paths checked first."""

import json

import pytest

from nidm_ros.cli import main
from nidm_ros.commands import simulate as command


@pytest.mark.parametrize(('arguments', 'words'), [
    (['simulate', '--episodes', '2', '--out', '/dev/null/x.npz'], '/dev/null is not a folder'),
    (['dataset', '--episodes', '2', '--out', '/dev/null/x.npz'], '/dev/null is not a folder'),
    (['simulate', '--episodes', '2', '--set', 'scenario.vehicle_counts=[100000]'], 'for one step; the limit is'),
    (['simulate', '--episodes', '100000000', '--out', '{tmp}/log.npz'], 'more than the 2.15 GB limit; at most'),
    (['dataset', '--episodes', '100000000', '--out', '{tmp}/data.npz'], 'more than the 2.15 GB limit; at most'),
    (['simulate', '--episodes', '2', '--out', '{tmp}'], 'must end in .npz'),
    (['dataset', '--episodes', '2', '--out', '{tmp}/data'], 'must end in .npz'),
])
def test_impossible_requests_are_refused_before_any_work(tmp_path, capsys, arguments, words):
    assert main([a.replace('{tmp}', str(tmp_path)) for a in arguments]) == 2
    printed = capsys.readouterr()
    assert words in printed.err and 'Traceback' not in printed.err, printed.err
    assert 'saved' not in printed.out and 'wrote' not in printed.out
    assert list(tmp_path.iterdir()) == []


def test_a_folder_given_as_out_is_refused_and_a_file_is_written_under_its_own_name(tmp_path, capsys):
    (tmp_path / 'runs').mkdir()
    assert main(['simulate', '--episodes', '2', '--out', str(tmp_path / 'runs')]) == 2
    assert 'must end in .npz' in capsys.readouterr().err
    assert main(['simulate', '--episodes', '2', '--out', str(tmp_path / 'runs' / 'log.npz')]) == 0
    assert f'saved {tmp_path / "runs" / "log.npz"}' in capsys.readouterr().out
    assert [p.name for p in (tmp_path / 'runs').iterdir()] == ['log.npz']


def test_the_summary_streams_in_batches_and_equals_one_batch(monkeypatch, capsys):
    calls = []
    real = command.simulate

    def counting(world, config, seed, episodes, **kwargs):
        calls.append(len(episodes))
        return real(world, config, seed, episodes, **kwargs)

    monkeypatch.setattr(command, 'simulate', counting)
    monkeypatch.setattr(command, 'MAX_BATCH', 4)
    assert main(['simulate', '--episodes', '10', '--steps', '30', '--json']) == 0
    batched = json.loads(capsys.readouterr().out)
    assert calls == [4, 4, 2]  # never more than a batch in memory
    monkeypatch.setattr(command, 'MAX_BATCH', 256)
    assert main(['simulate', '--episodes', '10', '--steps', '30', '--json']) == 0
    assert json.loads(capsys.readouterr().out) == batched
    assert [row['episode'] for row in batched] == list(range(10))


def test_dataset_merged_cars_flag_takes_true_or_false_and_nothing_else(tmp_path, capsys):
    from nidm_ros.data.dataset import Dataset
    sizes = {}
    for value in ('true', 'false'):
        out = tmp_path / f'{value}.npz'
        assert main(['dataset', '--episodes', '6', '--seed', '1', '--merged-cars', value, '--out', str(out)]) == 0
        dataset = Dataset.load(out)
        assert dataset.config.merged_cars is (value == 'true')
        sizes[value] = (len(dataset.windows), int(dataset.track_info['from_ramp'].sum()))
    assert sizes['true'][0] > sizes['false'][0] and sizes['true'][1] == 6 and sizes['false'][1] == 0
    with pytest.raises(SystemExit) as stop:
        main(['dataset', '--merged-cars', 'maybe', '--out', str(tmp_path / 'x.npz')])
    assert stop.value.code == 2 and "expected true or false, got 'maybe'" in capsys.readouterr().err
