"""nidm analyze on bags with known answers: perfect and offset predictions, a collision, cut bags."""

import math

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from nidm_ros.cli import main
from nidm_ros.evaluation.analyze import analyze
from nidm_ros.mcap_io import BagWriter
from nidm_ros.sim import SimConfig, simulate
from nidm_ros.sim.config import with_overrides

STEPS, HORIZON, SAMPLES = 40, 10, 3
SCENE, TRUTH, PREDICTIONS = '/nidm/scene', '/nidm/ground_truth', '/nidm/predictions'


@pytest.fixture(scope='module')
def log():
    config = with_overrides(SimConfig(), {'scenario.vehicle_counts': [5], 'scenario.steps': STEPS})
    return simulate(config, seed=3, episodes=2)


def write_bag(path, log, offset=0.0, collide_at=None, cut=False):
    """
    Write the scenes and truth of the log, and predictions every 5 steps from the true future + offset.

    The predictions are in the layout the predictor publishes (point 0 = the scene's state, then
    HORIZON steps).

    :param collide_at: (episode, step) whose prediction puts vehicle 1 onto vehicle 2 in sample 0.
    """
    from builtin_interfaces.msg import Duration

    from nidm_msgs.msg import (
        DriverTruth,
        GroundTruth,
        ParameterSummary,
        PredictionArray,
        TrafficScene,
        VehiclePrediction,
        VehicleState,
    )

    writer = BagWriter(path, chunk_size=20_000)
    writer.add_topic(SCENE, 'nidm_msgs/msg/TrafficScene')
    writer.add_topic(TRUTH, 'nidm_msgs/msg/GroundTruth')
    writer.add_topic(PREDICTIONS, 'nidm_msgs/msg/PredictionArray')
    d = log.drivers
    time_ns = 0
    tenth = Duration(nanosec=100_000_000)
    for e in range(log.n_episodes):
        present = np.nonzero(d.exists[e])[0]
        ids = {i: 1000 * e + int(i) for i in present}  # ids never repeat across episodes
        for t in range(STEPS):
            time_ns += 100_000_000
            scene = TrafficScene(step_duration=tenth)
            scene.header.stamp.sec, scene.header.stamp.nanosec = divmod(time_ns, 1_000_000_000)
            scene.vehicles = [VehicleState(id=ids[i], lane=int(log.lane[e, t, i]),
                                           position=float(log.position[e, t, i]),
                                           lateral=float(log.lateral[e, t, i]), speed=float(log.speed[e, t, i]),
                                           length=5.0, width=2.0) for i in present]
            truth = GroundTruth(header=scene.header, episode=e, step=t, drivers=[DriverTruth(
                vehicle_id=ids[i], desired_speed=float(d.desired_speed[e, i]), time_headway=float(d.time_headway[e, i]),
                min_gap=float(d.min_gap[e, i]), max_accel=float(d.max_accel[e, i]), max_decel=float(d.max_decel[e, i]),
                attention_merger=float(log.attention[e, t, i]), attention_leader=1.0 - float(log.attention[e, t, i]))
                for i in present])
            writer.write(SCENE, serialize_message(scene), time_ns)
            writer.write(TRUTH, serialize_message(truth), time_ns)
            if t % 5 or t + HORIZON >= STEPS:
                continue
            prediction = PredictionArray(header=scene.header, model_name='oracle')
            for i in present:
                points = slice(t, t + 1 + HORIZON)  # point 0 is now
                position = np.tile(log.position[e, points, i] + offset, (SAMPLES, 1))
                lateral = np.tile(log.lateral[e, points, i], (SAMPLES, 1))
                if collide_at == (e, t) and i == 1:
                    position[0] = log.position[e, points, 2]
                    lateral[0] = log.lateral[e, points, 2]
                attention = np.tile(log.attention[e, t:t + HORIZON, i].astype(float), (SAMPLES, 1))
                p = VehiclePrediction(vehicle_id=ids[i], method=0, samples=SAMPLES, steps=HORIZON, time_step=tenth,
                                      length=5.0, width=2.0, weights=[1.0 / SAMPLES] * SAMPLES,
                                      position=position.ravel().tolist(),
                                      speed=np.tile(log.speed[e, points, i], (SAMPLES, 1)).ravel().tolist(),
                                      accel=[0.0] * SAMPLES * HORIZON, lateral=lateral.ravel().tolist(),
                                      attention_merger=attention.ravel().tolist(),
                                      attention_leader=(1 - attention).ravel().tolist())
                for name in ('desired_speed', 'time_headway', 'min_gap', 'max_accel', 'max_decel'):
                    value = float(getattr(d, name)[e, i])
                    setattr(p, name, [value] * SAMPLES)
                    setattr(p, name + '_summary', ParameterSummary(mean=value, std=0.0))
                prediction.predictions.append(p)
            writer.write(PREDICTIONS, serialize_message(prediction), time_ns)
    if cut:
        writer.flush()
        return path  # never closed: the file lacks its summary, as after SIGKILL
    writer.close()
    return path


def test_perfect_predictions_score_zero_and_the_truth(tmp_path, log):
    recording, (result,) = analyze(write_bag(tmp_path / 'bag', log))
    assert not recording.truncated and len(recording.scenes) == 2 * STEPS
    assert result.model_name == 'oracle' and result.predictions == 2 * len(range(0, STEPS - HORIZON, 5))
    assert np.allclose(result.rwse_position, 0.0, atol=1e-3) and np.allclose(result.rwse_speed, 0.0, atol=1e-3)
    assert result.horizon[0] == pytest.approx(0.1) and len(result.horizon) == HORIZON
    assert all(m == result.predicted_vehicles for m in result.matched)
    assert max(result.rwse_position_constant_speed) > 0.0
    assert result.collisions['count'] == 0
    for name, rho in result.parameter_correlation.items():
        assert rho == pytest.approx(1.0), name
    assert math.isnan(result.attention_auc) or result.attention_auc == pytest.approx(1.0)


def test_an_offset_shows_as_rwse_and_an_overlap_as_one_collision(tmp_path, log):
    _, (result,) = analyze(write_bag(tmp_path / 'offset', log, offset=2.0))
    assert np.allclose(result.rwse_position, 2.0, atol=1e-3)
    assert result.collisions['count'] == 0
    _, (result,) = analyze(write_bag(tmp_path / 'collision', log, collide_at=(1, 10)))
    assert result.collisions['count'] == 1
    assert result.collisions['rollouts'] == result.predictions * SAMPLES


def test_the_command_prints_the_summary_and_draws_the_plots(tmp_path, log, capsys):
    bag = write_bag(tmp_path / 'bag', log, offset=1.0)
    assert main(['analyze', str(bag), '--out', str(tmp_path / 'out')]) == 0
    printed = capsys.readouterr().out
    assert 'RWSE at 1 s: position 1.00 m' in printed
    assert 'collisions among predicted rollouts: 0 of' in printed
    for name in ('rwse.png', 'collisions.png', 'attention.png', 'parameters.png', 'summary.json'):
        assert (tmp_path / 'out' / name).is_file()


def test_an_out_that_is_a_file_is_a_one_line_error_and_the_file_stays(tmp_path, log, capsys):
    bag = write_bag(tmp_path / 'bag', log)
    taken = tmp_path / 'taken'
    taken.write_text('mine')
    assert main(['analyze', str(bag), '--out', str(taken)]) == 2
    err = capsys.readouterr().err
    assert 'is not a folder' in err and 'Traceback' not in err and taken.read_text() == 'mine'


def test_a_cut_bag_is_analysed_and_said_to_be_cut(tmp_path, log, capsys):
    bag = write_bag(tmp_path / 'bag', log, cut=True)
    assert main(['analyze', str(bag), '--no-plots', '--out', str(tmp_path / 'out')]) == 0
    assert 'WARNING: the bag is cut' in capsys.readouterr().out


def test_whatever_the_reader_found_wrong_is_a_warning(tmp_path, log, capsys):
    bag = write_bag(tmp_path / 'bag', log)
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: [broken')
    assert main(['analyze', str(bag), '--no-plots', '--out', str(tmp_path / 'out')]) == 0
    printed = capsys.readouterr().out
    assert 'WARNING: ' in printed and 'metadata.yaml' in printed and 'RWSE at 1 s' in printed


def test_a_damaged_header_is_a_clear_error(tmp_path, log, capsys):
    bag = write_bag(tmp_path / 'bag', log)
    path = next(bag.glob('*.mcap'))
    data = bytearray(path.read_bytes())
    data[8:40] = bytes(b ^ 0xFF for b in data[8:40])
    path.write_bytes(bytes(data))
    assert main(['analyze', str(bag), '--no-plots', '--out', str(tmp_path / 'out')]) == 2
    assert 'damaged MCAP header' in capsys.readouterr().err


def test_no_bag_or_no_scenes_is_a_clear_error(tmp_path, capsys):
    (tmp_path / 'junk.mcap').write_text('junk')
    assert main(['analyze', str(tmp_path / 'junk.mcap')]) == 2
    assert 'not an MCAP file' in capsys.readouterr().err
    assert main(['analyze', str(tmp_path / 'missing')]) == 2
    empty = tmp_path / 'empty'
    with BagWriter(empty) as writer:
        writer.add_topic('/other', 'std_msgs/msg/String')
    assert main(['analyze', str(empty)]) == 2
    assert 'no nidm_msgs/msg/TrafficScene messages' in capsys.readouterr().err


def test_the_shipped_sample_recording_analyses(tmp_path, capsys):
    from pathlib import Path

    import yaml

    sample = Path(__file__).resolve().parents[2] / 'recordings' / 'sample'
    info = yaml.safe_load((sample / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']}
    assert main(['analyze', str(sample), '--no-plots', '--out', str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    # every recorded scene, truth and prediction is read (the counts the bag's own metadata states)
    assert f"{counts['/nidm/scene']} scenes in" in printed and 'WARNING' not in printed
    assert f"{counts['/nidm/ground_truth']} ground truths, {counts['/nidm/predictions']} predictions" in printed
    assert 'RWSE at 5 s: position' in printed and 'nidm' in printed


def test_the_samples_are_scored_as_a_distribution(tmp_path, log):
    _, (perfect,) = analyze(write_bag(tmp_path / 'perfect', log))
    quality = perfect.sample_quality['position']
    assert quality['samples'] == SAMPLES and quality['calibrated_outside_share'] == pytest.approx(2 / (SAMPLES + 1))
    at_one = quality['horizons']['1']
    assert at_one['min_ade'] == pytest.approx(0.0, abs=1e-3) and at_one['crps'] == pytest.approx(0.0, abs=1e-3)
    assert at_one['outside_share'] == 0.0  # the truth is every sample: never strictly outside them
    for coverage in perfect.parameter_coverage_90.values():  # ties broken at random: about calibrated
        assert 0.6 <= coverage <= 1.0
    _, (offset,) = analyze(write_bag(tmp_path / 'offset', log, offset=3.0))
    at_one = offset.sample_quality['position']['horizons']['1']
    assert at_one['outside_share'] == 1.0 and at_one['miss_rate'] == 1.0  # 3 m off, every sample
    assert at_one['min_fde'] == pytest.approx(3.0, abs=1e-3) and at_one['crps'] == pytest.approx(3.0, abs=1e-3)
    assert at_one['rank_ks'] > at_one['calibrated_rank_ks']['high']
