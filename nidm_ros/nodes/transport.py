"""
The DDS transport of the nodes that publish large messages (the predictor, the replay node).

Fast DDS (rmw_fastrtps, ROS 2 Jazzy's default) sends data between processes of one machine through
a shared-memory segment of 512 KiB per participant. A message above that size is cut into
fragments, which costs about 10 ms more on localhost for a 1.6 MB PredictionArray (50 vehicles ×
20 samples × 5 s). The segment is the writer's: a larger one in the publishing process delivers
such a message whole, to every subscriber, whatever their settings.

`use_large_message_profile` points Fast DDS at the shipped profile (fastdds_large_messages.xml, a
16 MiB segment) before the node's participant exists, unless the user configured Fast DDS
themselves (a profile file of their own) or runs another RMW. It changes nothing else: discovery
stays where ROS_AUTOMATIC_DISCOVERY_RANGE puts it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import MutableMapping

PROFILE = Path(__file__).with_name('fastdds_large_messages.xml')
"""The shipped Fast DDS profile (package data)."""
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
"""Where Fast DDS 2.x (Jazzy) and 3.x look for a profile file; a user's own value is never replaced."""


def use_large_message_profile(environ: MutableMapping[str, str] = os.environ) -> bool:
    """
    Let this process's DDS participant use the shipped large-message profile; call before rclpy.init.

    :param environ: the process environment (Fast DDS reads it when the first participant is created).
    :return: whether the profile was set (False: the user has a profile of their own, another RMW
        is selected, or the file is missing from the installation).
    """
    if any(environ.get(name) for name in PROFILE_VARIABLES):
        return False
    if not environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp').startswith('rmw_fastrtps'):
        return False
    if not PROFILE.is_file():
        return False
    for name in PROFILE_VARIABLES:
        environ[name] = str(PROFILE)
    return True
