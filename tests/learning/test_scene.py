"""What every rollout shares: the channels a policy may see."""

import numpy as np
import torch

from nidm_ros.data.features import CH, TRACK_CHANNELS
from nidm_ros.learning.scene import observable, UNOBSERVED_CHANNELS


def test_observable_zeroes_exactly_the_unobserved_channels_of_an_array_and_of_a_tensor():
    channels = np.random.default_rng(0).normal(size=(3, 4, len(TRACK_CHANNELS))) + 10.0  # no channel is 0 already
    hidden = [CH[name] for name in UNOBSERVED_CHANNELS]
    seen = [i for i in range(len(TRACK_CHANNELS)) if i not in hidden]
    as_array = observable(channels)
    as_tensor = observable(torch.as_tensor(channels))
    assert isinstance(as_array, np.ndarray) and isinstance(as_tensor, torch.Tensor)
    assert np.array_equal(as_array, as_tensor.numpy())  # the same numbers, bit for bit
    assert np.all(as_array[..., hidden] == 0.0)
    assert np.array_equal(as_array[..., seen], channels[..., seen])
    assert as_tensor.dtype == torch.float64 and observable(torch.as_tensor(channels, dtype=torch.float32)).dtype \
        == torch.float32
    assert np.all(channels[..., hidden] != 0.0)  # the input is left as it was
