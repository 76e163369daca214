"""Training learns, is reproducible, and the train command writes what it promises and refuses bad input."""

import csv
import dataclasses
import json

import numpy as np
import pytest
import torch

from nidm_ros.cli import main
from nidm_ros.configuration import ConfigError
from nidm_ros.learning.checkpoint import load_checkpoint
from nidm_ros.learning.objective import HUBER_ONLY, Objective
from nidm_ros.learning.registry import build_policy
from nidm_ros.learning.train import train, TrainConfig, TrainingError
from tests.learning.helpers import TINY, tiny_config, tiny_policy


def loss_on(policy, data, context, index):
    torch.manual_seed(0)
    with torch.no_grad():
        return float(policy.loss(data.batch(index), context)['loss'])


def fit(policy, data, context, batch_size: int, steps: int = 200, kl_warmup_steps: int = 0) -> None:
    """Adam on random training batches, the KL weight rising over the first kl_warmup_steps."""
    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-3)
    generator = torch.Generator().manual_seed(0)
    for step in range(steps):
        index = data.train_index[torch.randint(len(data.train_index), (batch_size,), generator=generator)]
        if kl_warmup_steps:
            context.kl_scale = min(1.0, step / kl_warmup_steps)
        loss = policy.loss(data.batch(index), context)['loss']
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    context.kl_scale = 1.0


@pytest.mark.parametrize('model_name', ['nidm', 'cvae'])
@pytest.mark.parametrize('recipe', ['huber', 'score'])
def test_a_few_hundred_rollout_steps_cut_the_loss_by_a_clear_factor(
        model_name, recipe, short_dataset, short_data, short_context, short_score_context):
    dataset, data = short_dataset, short_data
    context = short_context if recipe == 'huber' else short_score_context
    policy = tiny_policy(model_name, dataset, seed=1)
    fixed = data.train_index[:256]
    before = loss_on(policy, data, context, fixed)
    fit(policy, data, context, batch_size=64 if recipe == 'huber' else 16, kl_warmup_steps=50)
    after = loss_on(policy, data, context, fixed)
    assert after < before / 3, (before, after)


@pytest.mark.parametrize('model_name', ['mlp', 'lstm', 'latent_mlp'])
def test_likelihood_training_raises_the_likelihood_of_the_data(model_name, short_dataset, short_data,
                                                               short_context):
    dataset, data, context = short_dataset, short_data, short_context
    policy = tiny_policy(model_name, dataset, seed=1)
    fixed = data.train_index[:512]
    before = loss_on(policy, data, context, fixed)
    fit(policy, data, context, batch_size=128)
    after = loss_on(policy, data, context, fixed)
    assert after < before - 0.5, (before, after)  # NLL in nats per action: e^0.5 ≈ 1.6 times likelier


def test_training_writes_best_checkpoint_and_loss_curves(dataset, data, tmp_path):
    out = tmp_path / 'nidm.pt'
    result = train('nidm', data, out, TrainConfig(epochs=2, batch_size=256, kl_warmup_steps=2),
                   tiny_config('nidm', dataset), progress=False)
    assert out.is_file() and result.best_epoch in (1, 2)
    rows = list(csv.DictReader(open(tmp_path / 'nidm_loss.csv')))
    assert [int(r['epoch']) for r in rows] == [1, 2]
    assert {'train_loss', 'val_loss', 'val_score', 'val_theta_spread', 'val_kl'} <= set(rows[0])
    assert 'val_prior_loss' not in rows[0]  # the score's rollouts are the prior's already
    assert min(float(r['val_loss']) for r in rows) == pytest.approx(result.best_val_loss, rel=1e-5)
    steps = list(csv.DictReader(open(tmp_path / 'nidm_steps.csv')))
    assert len(steps) == result.steps and (tmp_path / 'nidm_loss.png').stat().st_size > 1000
    _, info = load_checkpoint(out)
    assert info.metrics['best_val_loss'] == pytest.approx(result.best_val_loss)
    assert info.metrics['epochs_run'] == 2 and info.dataset['seed'] == dataset.config.seed


def test_training_with_the_huber_recipe_also_validates_prior_rollouts(dataset, data, tmp_path):
    out = tmp_path / 'cvae.pt'
    train('cvae', data, out, TrainConfig(epochs=1, batch_size=256, max_steps=2, rollout_loss=HUBER_ONLY),
          tiny_config('cvae', dataset), progress=False)
    rows = list(csv.DictReader(open(tmp_path / 'cvae_loss.csv')))
    assert {'val_accel', 'val_displacement', 'val_prior_loss'} <= set(rows[0]) and 'val_score' not in rows[0]
    _, info = load_checkpoint(out)
    assert info.train_config['rollout_loss']['score'] == 'none'


def test_training_twice_with_one_seed_gives_identical_weights(dataset, data, tmp_path):
    weights = []
    for run in range(2):
        out = tmp_path / f'run{run}' / 'lstm.pt'
        train('lstm', data, out, TrainConfig(epochs=1, batch_size=128, max_steps=5, seed=4),
              tiny_config('lstm', dataset), progress=False)
        weights.append(torch.load(out, weights_only=True)['state_dict'])
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


def test_train_command_trains_from_the_command_line(dataset_path, tmp_path, capsys):
    out = tmp_path / 'mlp.pt'
    code = main(['train', '--model', 'mlp', '--dataset', str(dataset_path), '--out', str(out), '--epochs', '1',
                 '--max-steps', '3', '--seed', '7', '--set', 'hidden=8', '--no-progress'])
    assert code == 0 and out.is_file()
    policy, info = load_checkpoint(out)
    assert info.model_config.hidden == 8 and info.train_config['seed'] == 7 and info.train_config['max_steps'] == 3
    assert 'best validation loss' in capsys.readouterr().out


def test_train_command_refuses_a_missing_or_foreign_dataset(tmp_path, capsys):
    assert main(['train', '--model', 'nidm', '--dataset', str(tmp_path / 'none.npz'), '--out',
                 str(tmp_path / 'x.pt')]) == 2
    foreign = tmp_path / 'foreign.npz'
    np.savez(foreign, meta=np.array(json.dumps({'format': 'someone-else/3'})), tracks=np.zeros((1, 2, 3)))
    assert main(['train', '--model', 'nidm', '--dataset', str(foreign), '--out', str(tmp_path / 'x.pt')]) == 2
    garbage = tmp_path / 'garbage.npz'
    garbage.write_bytes(b'not a zip file at all')
    assert main(['train', '--model', 'nidm', '--dataset', str(garbage), '--out', str(tmp_path / 'x.pt')]) == 2
    err = capsys.readouterr().err
    assert 'no such dataset' in err and 'format' in err and 'not a readable' in err
    assert not (tmp_path / 'x.pt').exists()


def test_train_command_refuses_unknown_model_settings(dataset_path, tmp_path, capsys):
    code = main(['train', '--model', 'mlp', '--dataset', str(dataset_path), '--out', str(tmp_path / 'm.pt'),
                 '--set', 'hiden=8'])
    err = capsys.readouterr().err
    assert code == 2 and 'unknown configuration key' in err and 'hidden' in err  # the known ones are named
    code = main(['train', '--model', 'mlp', '--dataset', str(dataset_path), '--out', str(tmp_path / 'm.pt'),
                 '--epochs', '0'])
    assert code == 2


def test_objective_is_the_policy_loss(dataset, data, context):
    policy = tiny_policy('cvae', dataset)
    batch = data.batch(data.train_index[:8])
    torch.manual_seed(3)
    direct = policy.loss(batch, context)
    torch.manual_seed(3)
    wrapped = Objective(policy)(batch, context)
    assert set(direct) == set(wrapped) == {'loss', 'accel', 'displacement', 'kl'}
    assert all(torch.equal(direct[k], wrapped[k]) for k in direct)
    assert set(TINY) == {'nidm', 'cvae', 'mlp', 'lstm', 'latent_mlp'}


@pytest.mark.parametrize('fraction, prior_learns', [(0.0, False), (1.0, True)])
def test_the_prior_learns_from_rollouts_only_under_the_hybrid_objective(fraction, prior_learns, short_dataset,
                                                                        short_data, short_context):
    config = dataclasses.replace(tiny_config('nidm', short_dataset), kl_weight=0.0, prior_rollout_fraction=fraction)
    torch.manual_seed(0)
    policy = build_policy('nidm', config, short_dataset.scaler).train()
    policy.loss(short_data.batch(short_data.train_index[:32]), short_context)['loss'].backward()
    prior_grad = sum(p.grad.abs().sum() for p in policy.encoder.prior.parameters() if p.grad is not None)
    posterior_grad = sum(p.grad.abs().sum() for p in policy.encoder.posterior.parameters() if p.grad is not None)
    assert (prior_grad > 0) == prior_learns
    assert (posterior_grad > 0) == (not prior_learns)


def test_training_that_never_gives_a_finite_loss_writes_nothing_and_claims_nothing(dataset, tmp_path):
    from nidm_ros.learning.batches import WindowData
    from nidm_ros.learning.train import TrainingError

    poisoned = WindowData(dataclasses.replace(dataset, tracks=np.full_like(dataset.tracks, np.nan)))
    out = tmp_path / 'diverged.pt'
    config = TrainConfig(epochs=2, max_steps=4, batch_size=16, prior_val_windows=0)
    with pytest.raises(TrainingError, match='no epoch gave a finite validation loss.*no checkpoint written'):
        train('mlp', poisoned, out, config, tiny_config('mlp', dataset), progress=False)
    assert not out.exists()


def test_train_refuses_empty_truncated_and_all_nan_datasets_with_exit_code_2(dataset, dataset_path, tmp_path, capsys):
    empty = tmp_path / 'empty.npz'
    empty.write_bytes(b'')
    cut = tmp_path / 'cut.npz'
    cut.write_bytes(dataset_path.read_bytes()[:3000])
    nan = tmp_path / 'nan.npz'
    dataclasses.replace(dataset, tracks=np.full_like(dataset.tracks, np.nan)).save(nan)
    for path, words in ((empty, 'EOFError'), (cut, 'not a readable nidm dataset'), (nan, 'are not finite')):
        out = tmp_path / f'{path.stem}.pt'
        assert main(['train', '--model', 'mlp', '--dataset', str(path), '--out', str(out), '--epochs', '1',
                     '--no-progress']) == 2
        printed = capsys.readouterr()
        assert words in printed.err and 'Traceback' not in printed.err, printed.err
        assert not out.exists() and '->' not in printed.out  # no checkpoint named, none written


def test_training_from_a_checkpoint_starts_from_its_weights(dataset, data, tmp_path):
    first = tmp_path / 'first' / 'mlp.pt'
    train('mlp', data, first, TrainConfig(epochs=1, batch_size=128, max_steps=5, seed=4),
          tiny_config('mlp', dataset), progress=False)
    tuned = tmp_path / 'tuned' / 'mlp.pt'  # a learning rate far too small to move a weight: the start stays
    train('mlp', data, tuned, TrainConfig(epochs=1, batch_size=128, max_steps=2, seed=9, learning_rate=1e-30,
                                          init=str(first)),
          tiny_config('mlp', dataset), progress=False)
    start, after = (torch.load(p, weights_only=True)['state_dict'] for p in (first, tuned))
    assert all(torch.allclose(start[k], after[k]) for k in start)
    scratch = tmp_path / 'scratch' / 'mlp.pt'  # the same run without init: other weights
    train('mlp', data, scratch, TrainConfig(epochs=1, batch_size=128, max_steps=2, seed=9, learning_rate=1e-30),
          tiny_config('mlp', dataset), progress=False)
    other = torch.load(scratch, weights_only=True)['state_dict']
    assert not all(torch.allclose(start[k], other[k]) for k in start)
    assert load_checkpoint(tuned)[1].train_config['init'] == str(first)


def test_a_fine_tune_may_change_nidms_recipe_fields_but_not_its_architecture(dataset, data, tmp_path):
    first = tmp_path / 'first' / 'nidm.pt'
    base = tiny_config('nidm', dataset)
    train('nidm', data, first, TrainConfig(epochs=1, batch_size=64, max_steps=1, seed=4), base, progress=False)
    tuned = tmp_path / 'tuned' / 'nidm.pt'
    noisy = dataclasses.replace(base, merger_logit_noise=0.5, kl_weight=0.05, accel_clip=9.0)
    train('nidm', data, tuned, TrainConfig(epochs=1, batch_size=64, max_steps=1, seed=4, init=str(first)), noisy,
          progress=False)
    assert load_checkpoint(tuned)[1].model_config == noisy
    with pytest.raises(TrainingError, match='may change only'):
        train('nidm', data, tmp_path / 'x.pt', TrainConfig(epochs=1, batch_size=64, max_steps=1, init=str(first)),
              dataclasses.replace(base, mask_merger_behind=not base.mask_merger_behind), progress=False)
    assert not (tmp_path / 'x.pt').exists()


def test_train_command_fine_tunes_with_the_checkpoints_configuration_and_refuses_another_model(
        dataset_path, tmp_path, capsys):
    first = tmp_path / 'mlp.pt'
    assert main(['train', '--model', 'mlp', '--dataset', str(dataset_path), '--out', str(first), '--epochs', '1',
                 '--max-steps', '2', '--set', 'hidden=8', '--no-progress']) == 0
    tuned = tmp_path / 'tuned.pt'  # no --set: the configuration comes from the checkpoint
    assert main(['train', '--model', 'mlp', '--dataset', str(dataset_path), '--out', str(tuned), '--epochs', '1',
                 '--max-steps', '2', '--init', str(first), '--no-progress']) == 0
    assert load_checkpoint(tuned)[1].model_config.hidden == 8
    capsys.readouterr()
    assert main(['train', '--model', 'lstm', '--dataset', str(dataset_path), '--out', str(tmp_path / 'x.pt'),
                 '--init', str(first), '--no-progress']) == 2
    assert main(['train', '--model', 'mlp', '--dataset', str(dataset_path), '--out', str(tmp_path / 'x.pt'),
                 '--init', str(first), '--set', 'hidden=16', '--no-progress']) == 2
    assert main(['train', '--model', 'mlp', '--dataset', str(dataset_path), '--out', str(tmp_path / 'x.pt'),
                 '--init', str(tmp_path / 'none.pt'), '--no-progress']) == 2
    err = capsys.readouterr().err
    assert "holds a 'mlp' model" in err and 'another configuration' in err and 'none.pt' in err
    assert not (tmp_path / 'x.pt').exists() and len(err.strip().splitlines()) == 3


def _drawn_ratio(data, config: TrainConfig, chosen: torch.Tensor, epochs: int) -> float:
    """How many times as often, on average over `epochs` epochs, a chosen training window is drawn as another."""
    from nidm_ros.learning.train import _epoch_order
    assert 0 < chosen.sum() < len(chosen)
    drawn = torch.cat([_epoch_order(data, config, epoch) for epoch in range(1, epochs + 1)])
    per_window = torch.bincount(drawn, minlength=len(chosen)).double()  # draws of each window
    return float(per_window[chosen].mean() / per_window[~chosen].mean())


def test_early_windows_are_drawn_as_often_as_their_weight_says(data):
    from nidm_ros.learning.train import _epoch_order
    plain = _epoch_order(data, TrainConfig(), 1)
    assert torch.equal(plain.sort().values, torch.arange(len(data.train_index)))  # each window once
    early = data.windows[data.train_index, 1] <= data.history_steps - 1 + 10  # (n_train,)
    assert 3.5 < _drawn_ratio(data, TrainConfig(early_window_weight=4.0, early_window_steps=10), early, 20) < 4.5
    with pytest.raises(ConfigError, match='early_window_weight'):
        TrainConfig(early_window_weight=0.0).validate()


def test_windows_with_a_merger_ahead_are_drawn_as_often_as_their_weight_says(data):
    from nidm_ros.data.features import CH
    channels = data.tracks[data.windows[data.train_index, 0], data.windows[data.train_index, 1]]  # (n_train, C) at t
    ahead = (channels[:, CH['merger_exists']] > 0.5) & (channels[:, CH['merger_position']]
                                                        > channels[:, CH['ego_position']])
    assert torch.equal(data.merger_ahead(data.train_index), ahead)
    assert 2.6 < _drawn_ratio(data, TrainConfig(merger_window_weight=3.0), ahead, 20) < 3.4
    with pytest.raises(ConfigError, match='merger_window_weight'):
        TrainConfig(merger_window_weight=-1.0).validate()


def test_merged_cars_windows_are_drawn_as_often_as_their_weight_says(data):
    tracks = data.windows[data.train_index, 0].numpy()
    merged_car = torch.from_numpy(data.dataset.track_info['from_ramp'][tracks])  # (n_train,)
    assert torch.equal(data.from_ramp(data.train_index), merged_car)
    assert 0.18 < _drawn_ratio(data, TrainConfig(merged_car_window_weight=0.25), merged_car, 40) < 0.32
    with pytest.raises(ConfigError, match='merged_car_window_weight'):
        TrainConfig(merged_car_window_weight=0.0).validate()


def test_a_training_record_from_before_the_merged_car_weight_reads_as_weight_one():
    import dataclasses
    record = dataclasses.asdict(TrainConfig(merged_car_window_weight=5.0))
    assert TrainConfig.of_mapping(record).merged_car_window_weight == 5.0
    del record['merged_car_window_weight']  # as models/cvae.pt's train_config, written before the field
    assert TrainConfig.of_mapping(record).merged_car_window_weight == 1.0


def test_a_batch_whose_rollouts_cannot_fit_in_free_memory_is_refused_before_training(
        dataset_path, tmp_path, capsys, monkeypatch):
    import nidm_ros.learning.train as training
    monkeypatch.setattr(training, 'available_memory', lambda: 64 * 1024 ** 2)  # 64 MiB free
    out = tmp_path / 'nidm.pt'
    command = ['train', '--model', 'nidm', '--dataset', str(dataset_path), '--out', str(out), '--max-steps', '1',
               '--no-progress', *[f'--set={k}={v}' for k, v in TINY['nidm'].items()]]
    assert main(command + ['--batch-size', '512', '--prior-samples', '64']) == 2
    err = capsys.readouterr().err
    assert 'lower --batch-size or --prior-samples' in err and 'Traceback' not in err and not out.exists()
    monkeypatch.setattr(training, 'available_memory', lambda: None)  # unknown: no refusal
    assert main(command + ['--batch-size', '4', '--prior-samples', '2']) == 0 and out.exists()


@pytest.mark.parametrize('model, setting, words', [
    ('mlp', 'hidden=-3', 'hidden must be >= 1'), ('mlp', 'hidden_layers=-1', '>= 0'),
    ('cvae', 'kl_weight=-1', 'kl_weight must be a finite number >= 0'),
    ('nidm', 'accel_clip=0', 'accel_clip must be > 0'), ('nidm', 'prior_rollout_fraction=3', 'in [0, 1]'),
])
def test_a_model_setting_that_cannot_build_or_train_it_is_a_one_line_error(
        model, setting, words, dataset_path, tmp_path, capsys):
    assert main(['train', '--model', model, '--dataset', str(dataset_path), '--out', str(tmp_path / 'm.pt'),
                 '--set', setting]) == 2
    err = capsys.readouterr().err
    assert words in err and 'Traceback' not in err


def test_a_checkpoint_path_that_cannot_be_written_is_refused_before_training(dataset_path, tmp_path, capsys):
    taken = tmp_path / 'taken'
    taken.write_text('mine')
    for out, words in ((tmp_path, 'is a folder'), (taken / 'mlp.pt', 'is not a folder')):
        assert main(['train', '--model', 'mlp', '--dataset', str(dataset_path), '--out', str(out),
                     '--no-progress']) == 2
        captured = capsys.readouterr()
        assert words in captured.err and 'Traceback' not in captured.err and 'epoch' not in captured.out
    assert taken.read_text() == 'mine' and sorted(p.name for p in tmp_path.iterdir()) == ['taken']
