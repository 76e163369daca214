"""The calibration figure draws from the summaries' plain data alone."""

import json

import numpy as np

from nidm_ros.evaluation import calibration as cal
from nidm_ros.evaluation.calibration_figures import calibration_figure
from nidm_ros.evaluation.intervals import BootstrapConfig


def test_the_figure_of_several_models_is_written_from_json_round_tripped_summaries(tmp_path):
    rng = np.random.default_rng(0)
    true = rng.normal(size=(210, 100)).cumsum(axis=1)
    summaries = {}
    for name, spread in (('calibrated', 1.0), ('narrow', 0.3), ('point', 0.0)):
        predicted = (true[:, None] + spread * rng.normal(size=(210, 10, 100)).cumsum(axis=2)
                     + rng.normal(size=(210, 1, 1)))
        summary = cal.summarize_sample_quality(cal.sample_quality(predicted, true, dt=0.1), BootstrapConfig(200))
        summaries[name] = json.loads(json.dumps(summary))
    path = calibration_figure(summaries, tmp_path / 'figures' / 'calibration.png',
                              labels={'narrow': 'too narrow'}, title='position')
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and path.stat().st_size > 20000
