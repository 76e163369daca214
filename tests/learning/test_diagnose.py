"""The validation diagnosis: calibration figures that tell calibrated from overconfident samples, held-out windows."""

import json

import numpy as np
import pytest
import torch

from nidm_ros.cli import main as nidm
from nidm_ros.learning.batches import WindowData
from nidm_ros.learning.checkpoint import load_checkpoint
from nidm_ros.learning.diagnose import sample_calibration
from nidm_ros.learning.train import train, TrainConfig
from tests.learning.helpers import tiny_config


def synthetic(drivers: int, samples: int, width: float, seed: int = 0):
    """Truth and samples of a random walk over 50 steps; samples `width` times as spread as the truth."""
    rng = np.random.default_rng(seed)
    walk = lambda *shape: np.cumsum(rng.normal(size=shape), axis=-1)  # noqa: E731
    true = walk(drivers, 50)
    predicted = width * walk(drivers, samples, 50)
    theta_true = rng.uniform(0, 1, (drivers, 5))
    theta = (rng.uniform(0, 1, (drivers, samples, 5)) if width == 1.0
             else 0.5 + 0.1 * (rng.uniform(0, 1, (drivers, samples, 5))))
    return predicted, true, theta, theta_true


def test_calibrated_samples_show_the_calibrated_figures_and_narrow_ones_do_not():
    position, true, theta, true_theta = synthetic(4000, 10, 1.0)
    calibrated = sample_calibration(position, true, 0.1, theta, true_theta)
    assert calibrated['calibrated_outside'] == pytest.approx(2 / 11)
    assert all(abs(v - 2 / 11) < 0.025 for v in calibrated['outside'].values()), calibrated['outside']
    assert all(v < 0.04 for v in calibrated['rank_ks'].values()), calibrated['rank_ks']
    assert all(abs(v - calibrated['calibrated_theta_coverage']) < 0.03 for v in calibrated['theta_coverage'].values())
    position, true, theta, true_theta = synthetic(4000, 10, 0.4)
    narrow = sample_calibration(position, true, 0.1, theta, true_theta)
    assert all(v > 0.5 for v in narrow['outside'].values()) and all(v > 0.15 for v in narrow['rank_ks'].values())
    assert all(v < 0.4 for v in narrow['theta_coverage'].values())
    assert set(calibrated['outside']) == {1.0, 3.0, 5.0}


def test_the_calibration_split_holds_whole_validation_episodes_out(data):
    selection, calibration = data.validation_split(0.5, seed=3)
    assert len(selection) + len(calibration) == len(data.val_index) and len(calibration) > 0
    episode = torch.as_tensor(data.dataset.track_info['episode'])
    assert not set(episode[data.windows[selection, 0]].tolist()) & set(episode[data.windows[calibration, 0]].tolist())
    assert len(data.validation_split(0.0)[1]) == 0
    with pytest.raises(ValueError):
        data.validation_split(1.0)


def test_the_diagnose_command_reports_calibration_on_the_held_out_windows(dataset, dataset_path, tmp_path, capsys):
    data = WindowData(dataset)
    out = tmp_path / 'nidm.pt'
    train('nidm', data, out, TrainConfig(epochs=1, max_steps=1, batch_size=16, calibration_holdout=0.5, val_windows=64),
          tiny_config('nidm', dataset), progress=False)
    _, info = load_checkpoint(out)
    assert info.dataset['calibration_windows'] == len(data.validation_split(0.5, 2021)[1]) > 0
    figures = tmp_path / 'diagnosis.json'
    assert nidm(['diagnose', str(out), '--dataset', str(dataset_path), '--windows', '50', '--samples', '4',
                 '--json', str(figures)]) == 0
    printed = capsys.readouterr().out
    assert '50 calibration windows' in printed and 'truth outside the samples' in printed and 'θ_IDM inside' in printed
    result = json.loads(figures.read_text())[str(out)]
    assert result['samples'] == 4 and 0 <= result['outside']['1.0'] <= 1
    held_out = tmp_path / 'all.pt'
    train('nidm', data, held_out, TrainConfig(epochs=1, max_steps=1, batch_size=16, calibration_holdout=0.0),
          tiny_config('nidm', dataset), progress=False)
    assert nidm(['diagnose', str(held_out), '--dataset', str(dataset_path)]) == 2
    assert 'no training held validation episodes out' in capsys.readouterr().err
    # beside one that held episodes out, it is scored on that one's windows: the rows compare
    both = tmp_path / 'both.json'
    assert nidm(['diagnose', str(out), str(held_out), '--dataset', str(dataset_path), '--windows', '50', '--samples',
                 '4', '--json', str(both)]) == 0
    assert capsys.readouterr().out.count('50 calibration windows') == 1
    scored = json.loads(both.read_text())
    assert scored[str(out)] == result and set(scored) == {str(out), str(held_out)}
    assert nidm(['diagnose', str(out), '--dataset', str(dataset_path), '--samples', '0']) == 2
    capsys.readouterr()
    assert nidm(['diagnose', str(out), '--dataset', str(dataset_path), '--samples', '100000000']) == 2  # 2 PB
    assert 'lower --windows or --samples' in capsys.readouterr().err
    assert nidm(['diagnose', str(tmp_path / 'none.pt'), '--dataset', str(dataset_path)]) == 2


def test_early_steps_draws_only_the_windows_that_start_where_the_closed_loop_does(dataset, dataset_path, tmp_path,
                                                                                  capsys):
    from nidm_ros.learning.diagnose import diagnosis_windows
    data = WindowData(dataset)
    out = tmp_path / 'nidm.pt'
    train('nidm', data, out, TrainConfig(epochs=1, max_steps=1, batch_size=16, calibration_holdout=0.5, val_windows=64),
          tiny_config('nidm', dataset), progress=False)
    early = diagnosis_windows(data, [out], 'calibration', 10_000, 0, early_steps=6)
    every = diagnosis_windows(data, [out], 'calibration', 10_000, 0)
    starts = data.windows[early, 1]
    assert 0 < len(early) < len(every) and (starts <= data.history_steps - 1 + 6).all()
    assert set(early.tolist()) <= set(every.tolist())
    assert nidm(['diagnose', str(out), '--dataset', str(dataset_path), '--early-steps', '6', '--windows', '20',
                 '--samples', '2']) == 0
    assert nidm(['diagnose', str(out), '--dataset', str(dataset_path), '--early-steps', '-1', '--windows', '20',
                 '--samples', '2']) == 0
    capsys.readouterr()
