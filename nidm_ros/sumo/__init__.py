"""
The SUMO world: the ramp-merge road in Eclipse SUMO, with SUMO's own drivers (numpy and libsumo).

A second ground truth that nobody here wrote: EIDM car following with reaction time and
imperfection, LC2013 merges, an acceleration lane with a hard end. Drivers are drawn from ψ
exactly as in the built-in world, and episodes are logged as the built-in world's
`EpisodeLog`. The public surface: `SumoConfig`, `SumoScenario` (the network: the project's or
a user's .sumocfg, with its mapping), `SumoEpisode` (one episode stepped by the
caller, the closed loop's entry point), `simulate` (batches in parallel processes) and the
network (`RampNetwork`, `network_file`). The closed-loop protocol in SUMO
(`nidm_ros.sumo.closed_loop`) and the cross-world evaluation (`nidm_ros.sumo.cross_world`,
`nidm_ros.sumo.report`) need torch and are imported from their modules. See docs/sumo.md.
"""

from nidm_ros.sumo.config import CAR_FOLLOWING_MODELS, LANE_CHANGE_MODELS, SumoConfig, SumoError, SumoScenario
from nidm_ros.sumo.episodes import run_episode, simulate
from nidm_ros.sumo.net import build_network, network_file, RampNetwork, scenario_network
from nidm_ros.sumo.world import close_simulation, SumoEpisode

__all__ = [
    'CAR_FOLLOWING_MODELS', 'LANE_CHANGE_MODELS', 'RampNetwork', 'SumoConfig', 'SumoEpisode', 'SumoError',
    'SumoScenario', 'build_network', 'close_simulation', 'network_file', 'run_episode', 'scenario_network', 'simulate',
]
