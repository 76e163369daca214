"""Checkpoints carry everything a policy needs, reproduce it exactly, and reject bad files clearly."""

import dataclasses

import pytest
import torch

from nidm_ros.data.features import FEATURES
from nidm_ros.learning.checkpoint import (
    CHECKPOINT_FORMAT,
    CheckpointError,
    content_digest,
    load_checkpoint,
    save_checkpoint,
    seal_checkpoint,
)
from nidm_ros.learning.objective import rollout
from nidm_ros.learning.train import TrainConfig
from tests.learning.helpers import tiny_config, tiny_policy


def save(policy, name, dataset, path, config=None):
    return save_checkpoint(path, policy, model_name=name, model_config=config or tiny_config(name, dataset),
                           train_config=TrainConfig(), scaler=dataset.scaler, sim_config=dataset.sim_config,
                           dataset={'seed': dataset.config.seed, 'config': dataclasses.asdict(dataset.config)},
                           metrics={'best_val_loss': 0.5})


def predictions(policy, data, context, seed=11):
    batch = data.batch(data.train_index[:6])
    torch.manual_seed(seed)
    with torch.no_grad():
        state = policy.begin(batch.history, 3)
        result, state = rollout(policy, state, batch.channels.repeat_interleave(3, 0), context.features, context.dt)
    return result, policy.idm_parameters(state)


def test_checkpoint_round_trip_reproduces_predictions_exactly(model_name, dataset, data, context, tmp_path):
    policy = tiny_policy(model_name, dataset, seed=2).eval()
    path = save(policy, model_name, dataset, tmp_path / f'{model_name}.pt')
    loaded, info = load_checkpoint(path)
    assert type(loaded) is type(policy) and not loaded.training
    before, theta_before = predictions(policy, data, context)
    after, theta_after = predictions(loaded, data, context)
    for a, b in zip(before, after):
        assert (a is None and b is None) or torch.equal(a, b)
    assert (theta_before is None and theta_after is None) or torch.equal(theta_before, theta_after)


def test_checkpoint_carries_config_features_scaler_and_dataset(dataset, tmp_path):
    policy = tiny_policy('nidm', dataset)
    path = save(policy, 'nidm', dataset, tmp_path / 'nidm.pt')
    payload = torch.load(path, weights_only=True)  # plain data and tensors only
    assert payload['format'] == CHECKPOINT_FORMAT and payload['model'] == 'nidm'
    assert payload['features'] == [list(f) for f in FEATURES]
    _, info = load_checkpoint(path)
    assert info.model_config == tiny_config('nidm', dataset)
    assert info.scaler == dataset.scaler and info.sim_config == dataset.sim_config
    assert info.dataset['seed'] == dataset.config.seed and info.metrics['best_val_loss'] == 0.5
    assert info.dt == dataset.sim_config.road.dt and info.ramp_end == dataset.sim_config.road.ramp_end
    assert info.dataset['config']['history_steps'] == dataset.config.history_steps


def test_missing_truncated_or_foreign_files_raise_checkpoint_error(dataset, tmp_path):
    with pytest.raises(CheckpointError, match='no such checkpoint'):
        load_checkpoint(tmp_path / 'absent.pt')
    good = save(tiny_policy('mlp', dataset), 'mlp', dataset, tmp_path / 'good.pt')
    truncated = tmp_path / 'truncated.pt'
    truncated.write_bytes(good.read_bytes()[:2000])
    with pytest.raises(CheckpointError, match='not a readable checkpoint'):
        load_checkpoint(truncated)
    garbage = tmp_path / 'garbage.pt'
    garbage.write_bytes(b'\x00\x01 definitely not a checkpoint' * 10)
    with pytest.raises(CheckpointError, match='not a readable checkpoint'):
        load_checkpoint(garbage)
    foreign = tmp_path / 'foreign.pt'
    torch.save({'weights': torch.zeros(3)}, foreign)
    with pytest.raises(CheckpointError, match='format'):
        load_checkpoint(foreign)


def test_a_checkpoint_with_pickled_code_is_refused(tmp_path):
    path = tmp_path / 'pickled.pt'
    torch.save({'format': CHECKPOINT_FORMAT, 'model': 'nidm', 'config': TrainConfig()}, path)
    with pytest.raises(CheckpointError, match='not a readable checkpoint'):
        load_checkpoint(path)


def test_mismatched_weights_config_or_features_raise_checkpoint_error(dataset, tmp_path):
    policy = tiny_policy('lstm', dataset)
    other = dataclasses.replace(tiny_config('lstm', dataset), hidden=32)
    path = save(policy, 'lstm', dataset, tmp_path / 'mismatch.pt', config=other)
    with pytest.raises(CheckpointError, match="does not match the 'lstm' model"):
        load_checkpoint(path)
    payload = torch.load(save(policy, 'lstm', dataset, tmp_path / 'lstm.pt'), weights_only=True)
    for key, value, message in (('features', [['speed', 'm/s', '']], 'other features'),
                                ('model', 'transformer', 'unknown model'),
                                ('format', 'nidm_ros.checkpoint/0', 'format')):
        bad = dict(payload, **{key: value})
        torch.save(bad, tmp_path / 'bad.pt')
        with pytest.raises(CheckpointError, match=message):
            load_checkpoint(tmp_path / 'bad.pt')
    bad = dict(payload, model_config=dict(payload['model_config'], hidden='wide'))
    bad['digest'] = content_digest(bad)  # a consistent file whose configuration is wrong
    torch.save(bad, tmp_path / 'bad.pt')
    with pytest.raises(CheckpointError, match='expected an integer'):
        load_checkpoint(tmp_path / 'bad.pt')


def test_the_shipped_nidm_may_brake_as_hard_as_its_world_lets_any_vehicle():
    """At the authors' clip of ±6 m/s², NIDM's late-braking followers collided where the world allows 9 m/s²."""
    from nidm_ros.nodes.model_files import shipped_model_path

    policy, info = load_checkpoint(shipped_model_path('nidm'))
    assert policy.config.accel_clip >= info.sim_config.vehicles.braking_limit


def test_a_damaged_copy_never_loads_as_a_different_model(tmp_path):
    """30 copies of the shipped nidm.pt with 20 flipped bytes each: refused, or exactly the original weights."""
    import numpy as np

    from nidm_ros.nodes.model_files import shipped_model_path

    original = shipped_model_path('nidm').read_bytes()
    weights = load_checkpoint(shipped_model_path('nidm'))[0].state_dict()
    rng = np.random.default_rng(7)
    refused = 0
    for copy in range(30):
        data = bytearray(original)
        for position in rng.choice(len(data), 20, replace=False):
            data[position] ^= 0xFF
        path = tmp_path / f'copy_{copy}.pt'
        path.write_bytes(bytes(data))
        try:
            policy, _ = load_checkpoint(path)
        except CheckpointError:
            refused += 1
            continue
        assert all(torch.equal(policy.state_dict()[k], v) for k, v in weights.items()), f'copy {copy} loaded changed'
    assert refused >= 25  # nearly every flip hits content; a flip in zip padding changes nothing


def test_random_bytes_and_missing_digests_are_clear_errors(dataset, tmp_path):
    noise = tmp_path / 'noise.pt'
    noise.write_bytes(bytes(np_random_bytes(5000)))
    with pytest.raises(CheckpointError, match='not a readable checkpoint'):
        load_checkpoint(noise)  # was an IndexError from inside torch.load
    path = save(tiny_policy('mlp', dataset), 'mlp', dataset, tmp_path / 'old.pt')
    payload = torch.load(path, weights_only=True)
    del payload['digest']  # as nidm_ros wrote checkpoints before digests
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match='no content digest.*seal'):
        load_checkpoint(path)
    assert seal_checkpoint(path).startswith('sha256:')
    assert load_checkpoint(path)[1].digest == content_digest(torch.load(path, weights_only=True))


def np_random_bytes(count):
    import numpy as np

    return np.random.default_rng(1).integers(0, 256, count, dtype=np.uint8).tobytes()


def test_saving_never_changes_the_umask_and_gives_the_usual_file_mode(dataset, tmp_path, monkeypatch):
    import os
    import stat

    previous = os.umask(0o027)
    try:
        def forbidden(mask):
            raise AssertionError('os.umask changes the mask of every thread')

        monkeypatch.setattr(os, 'umask', forbidden)
        path = save(tiny_policy('mlp', dataset), 'mlp', dataset, tmp_path / 'mode.pt')
    finally:
        monkeypatch.undo()
        os.umask(previous)
    assert stat.S_IMODE(path.stat().st_mode) == 0o640  # 0o666 less the umask, as any new file
    assert [p.name for p in tmp_path.iterdir()] == ['mode.pt']  # no temporary file left


def test_nidm_evaluate_refuses_a_random_bytes_checkpoint_with_exit_code_2(tmp_path, capsys):
    from nidm_ros.cli import main

    (tmp_path / 'mlp.pt').write_bytes(np_random_bytes(5000))
    assert main(['evaluate', '--models', 'mlp', '--checkpoints', str(tmp_path), '--out', str(tmp_path / 'r.md')]) == 2
    assert 'not a readable checkpoint' in capsys.readouterr().err
