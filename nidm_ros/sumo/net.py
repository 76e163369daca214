"""
The SUMO road network: the project's plain-XML ramp description, SUMO's netconvert, a cache, users' networks.

`nidm_ros/sumo/network/` holds the nodes, edges and connections of the built-in world's road
(RoadConfig defaults). `network_file()` runs netconvert from the eclipse-sumo wheel on them once
and keeps the .net.xml in a cache, keyed by the plain files, the options and the SUMO version;
the output is deterministic apart from netconvert's header comment. `RampNetwork` reads a
network back with sumolib (the project's, or a user's named by a .sumocfg and mapped by a
`SumoScenario`), checks that it is a ramp merge laid out in the built-in world's coordinates, and
is what the world uses to place vehicles and to map SUMO lanes to the built-in world's lanes;
`fit(road)` gives the road the network is, and refuses a RoadConfig that differs from it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
import hashlib
import os
from pathlib import Path
import subprocess
import tempfile
import xml.etree.ElementTree as ElementTree

from nidm_ros.sim.config import ConfigError, RoadConfig

# Re-exported (`X as X`, and noqa for flake8): the route and lane names of the network built here.
from nidm_ros.sumo.config import ACCELERATION_LANE as ACCELERATION_LANE  # noqa: F401
from nidm_ros.sumo.config import MAIN_ROAD_END_EDGE as MAIN_ROAD_END_EDGE  # noqa: F401
from nidm_ros.sumo.config import MAIN_ROUTE as MAIN_ROUTE  # noqa: F401
from nidm_ros.sumo.config import RAMP_ROUTE as RAMP_ROUTE  # noqa: F401
from nidm_ros.sumo.config import SumoError, SumoScenario

NETWORK_DIR = Path(__file__).with_name('network')
"""The plain-XML description that the project keeps."""
PLAIN_FILES = {'node-files': 'ramp.nod.xml', 'edge-files': 'ramp.edg.xml', 'connection-files': 'ramp.con.xml'}
NETCONVERT_OPTIONS = (
    '--offset.disable-normalization', 'true',  # keep the road's own coordinates: x along it, y as RoadConfig's
    '--no-internal-links', 'true',  # no junction lanes: the edges join end to end
    '--no-turnarounds', 'true',
    '--junctions.corner-detail', '0',
    '--default.lanewidth', '3.75',
    '--precision', '3',  # the lane centres 1.875 and 5.625 m exactly
)
RAMP_VCLASS = 'custom1'
"""vClass of on-ramp vehicles, the only class allowed on the acceleration lane."""
MAIN_VCLASS = 'passenger'
"""vClass of main-road vehicles: they never enter the acceleration lane."""
GEOMETRY_TOLERANCE = 1e-6
"""Largest difference between the network and RoadConfig that still counts as equal [m]."""
SHAPE_TOLERANCE = 0.01
"""Largest distance of a lane's shape from its centre line in the built-in world's coordinates [m]
(netconvert writes 2 decimals by default)."""
FITTED_ROAD = ('main_length', 'ramp_start', 'ramp_end', 'lane_width')
"""RoadConfig fields that a network fixes."""


def sumo_home() -> Path:
    """Return the eclipse-sumo installation (SUMO_HOME) of this environment."""
    try:
        import sumo
    except ImportError:
        raise SumoError('SUMO is not installed: run `bash scripts/setup.sh` (it installs eclipse-sumo, '
                        'libsumo and sumolib from requirements.txt)') from None
    return Path(sumo.SUMO_HOME)


def sumo_version() -> str:
    """Return the installed SUMO version, e.g. '1.28.0'."""
    from importlib.metadata import version
    return version('eclipse-sumo')


def default_cache_dir() -> Path:
    """Where generated networks are kept: $XDG_CACHE_HOME/nidm_ros/sumo (or ~/.cache/nidm_ros/sumo)."""
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'nidm_ros' / 'sumo'


def network_key(plain_dir: Path = NETWORK_DIR) -> str:
    """Hash of everything the generated network depends on: plain files, options, SUMO version."""
    digest = hashlib.sha256()
    for option, name in PLAIN_FILES.items():
        digest.update(option.encode() + b'\0' + (plain_dir / name).read_bytes() + b'\0')
    digest.update('\0'.join(NETCONVERT_OPTIONS).encode() + b'\0' + sumo_version().encode())
    return digest.hexdigest()[:16]


def build_network(out: Path, plain_dir: Path = NETWORK_DIR) -> Path:
    """
    Run netconvert on the plain-XML description and write the network to out.

    :param out: the .net.xml to write (written to a temporary file first, then renamed, so that
        concurrent builders never see half a file).
    :param plain_dir: folder with the files of PLAIN_FILES.
    :return: out.
    """
    netconvert = sumo_home() / 'bin' / 'netconvert'
    out.parent.mkdir(parents=True, exist_ok=True)
    handle, partial = tempfile.mkstemp(suffix='.net.xml', dir=out.parent)
    os.close(handle)
    command = [str(netconvert), *(a for option, name in PLAIN_FILES.items()
                                  for a in (f'--{option}', str(plain_dir / name))),
               *NETCONVERT_OPTIONS, '--output-file', partial]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            raise SumoError(f'netconvert failed on {plain_dir}: {(done.stderr or done.stdout).strip()[-500:]}')
        os.replace(partial, out)
    except OSError as error:
        raise SumoError(f'cannot run netconvert ({netconvert}): {error}') from None
    finally:
        if os.path.exists(partial):
            os.unlink(partial)
    return out


def network_file(cache_dir: Path | None = None) -> Path:
    """
    Return the generated ramp network, built on first use and cached.

    :param cache_dir: the cache folder (default_cache_dir() by default; a private temporary
        folder if that cannot be written).
    :return: path of the .net.xml.
    """
    key = network_key()
    for folder in ((cache_dir,) if cache_dir is not None else
                   (default_cache_dir(), Path(tempfile.gettempdir()) / f'nidm_ros-sumo-{os.getuid()}')):
        path = Path(folder) / f'ramp-{key}.net.xml'
        if path.is_file():
            return path
        try:
            return build_network(path)
        except OSError:  # the folder cannot be written: try the next
            if cache_dir is not None:
                raise SumoError(f'cannot write the SUMO network to {folder}') from None
    raise SumoError('cannot write the SUMO network to any cache folder')


def scenario_network(scenario: SumoScenario) -> Path:
    """
    Return the .net.xml a scenario runs on: network_file() for the project's own, else the net-file of its .sumocfg.

    :raises SumoError: for a missing or unreadable .sumocfg, one without a net-file, or a net-file that is missing.
    """
    if scenario.own_network:
        return network_file()
    config = Path(scenario.config).expanduser()
    if not config.is_file():
        raise SumoError(f'sumo_config: no such file: {config}')
    try:
        root = ElementTree.parse(config).getroot()
    except (ElementTree.ParseError, OSError) as error:
        raise SumoError(f'sumo_config: {config} is no readable SUMO configuration ({error})') from None
    entry = root.find('./input/net-file')
    if entry is None:
        entry = root.find('.//net-file')
    value = (entry.get('value') or '').strip() if entry is not None else ''
    if not value or ',' in value:
        raise SumoError(f'sumo_config: {config} must name one network in <input><net-file value="..."/></input>')
    path = (config.parent / value).resolve()
    if not path.is_file():
        raise SumoError(f'sumo_config: the net-file of {config} does not exist: {path}')
    return path


@dataclass(frozen=True)
class RampNetwork:
    """The geometry of a ramp network (the project's or a user's), as the world needs it."""

    path: Path
    """The .net.xml file."""
    main_route: tuple[str, ...]
    """Edges a main-road vehicle drives, in order."""
    ramp_route: tuple[str, ...]
    """Edges an on-ramp vehicle drives, in order."""
    ramp_lanes: frozenset[str]
    """Lanes on the ramp side of the lane line (the ramp's own edges and the acceleration lane): RAMP_LANE."""
    edge_start: dict[str, float]
    """x where each edge of the routes begins [m]."""
    edge_lane: dict[str, dict[bool, int]]
    """Per edge, the lane index a vehicle uses: [False] for the main road, [True] for the ramp."""
    main_center: float
    """y of the main lane's centre line [m]."""
    ramp_center: float
    """y of the ramp lane's centre line [m]."""
    lane_width: float
    """Width of the lanes [m]."""
    ramp_start: float
    """x where the acceleration lane begins [m]."""
    ramp_end: float
    """x where the acceleration lane ends [m]."""
    main_length: float
    """x where the simulated main road ends (the main route continues it) [m]."""

    @staticmethod
    def load(path: Path | None = None, scenario: SumoScenario = SumoScenario()) -> 'RampNetwork':
        """
        Read and check a network: path (default: the scenario's, scenario_network) mapped by the scenario.

        :raises SumoError: for a file SUMO cannot read, or a network that is no ramp merge as docs/sumo.md says.
        """
        return _load(Path(path) if path is not None else scenario_network(scenario), scenario)

    def fit(self, road: RoadConfig) -> RoadConfig:
        """
        Return the road this network is: road with the network's geometry (FITTED_ROAD; road.dt stays).

        A field that differs from the network is taken from it where it has RoadConfig's default
        (it was not set), and refused otherwise.

        :raises ConfigError: for a field set to another value than the network's.
        """
        default, changes = RoadConfig(), {}
        for name in FITTED_ROAD:
            wanted, value = getattr(road, name), getattr(self, name)
            if abs(wanted - value) <= GEOMETRY_TOLERANCE:
                continue
            if wanted != getattr(default, name):
                raise ConfigError(f'road.{name} = {wanted:g} m, but the SUMO network ({self.path}) has '
                                  f"{value:g} m: the SUMO world runs on the network's road (leave road.{name} unset)")
            changes[name] = value
        return dataclasses.replace(road, **changes) if changes else road

    def check(self, road: RoadConfig) -> None:
        """Raise ConfigError if road is not exactly the road of this network."""
        for name in FITTED_ROAD:
            wanted, value = getattr(road, name), getattr(self, name)
            if abs(wanted - value) > GEOMETRY_TOLERANCE:
                raise ConfigError(f'road.{name} = {wanted:g} m, but the SUMO network ({self.path}) has '
                                  f'{value:g} m: the SUMO world runs on that network only')

    def placement(self, front: float, on_ramp: bool) -> tuple[tuple[str, ...], float, int]:
        """
        Where a vehicle whose front bumper is at x = front departs.

        :return: its route (from the edge it starts on), departPos on that edge [m] and departLane.
        """
        route = self.ramp_route if on_ramp else self.main_route
        starts = [self.edge_start[e] for e in route]
        if not starts[0] <= front:
            raise ConfigError(f'a vehicle would start with its front at x = {front:.2f} m, before the '
                              f'SUMO network begins (x = {starts[0]:g} m)')
        k = max(i for i, s in enumerate(starts) if s <= front)
        if on_ramp and front > self.ramp_end:
            raise ConfigError(f'an on-ramp vehicle would start at x = {front:.2f} m, past the end of the '
                              f'acceleration lane (x = {self.ramp_end:g} m)')
        return route[k:], front - starts[k], self.edge_lane[route[k]][on_ramp]


@lru_cache(maxsize=8)
def _load(path: Path, scenario: SumoScenario) -> RampNetwork:
    import sumolib

    try:
        net = sumolib.net.readNet(str(path))
    except Exception as error:  # noqa: BLE001 - sumolib raises whatever its XML parser does
        raise SumoError(f'SUMO cannot read the network {path}: {str(error).strip() or type(error).__name__}') from None
    edges = {}
    for name, route in (('main_edges', scenario.main_edges), ('ramp_edges', scenario.ramp_edges)):
        for a, b in zip(route, route[1:] + (None,)):
            if not net.hasEdge(a):
                raise SumoError(f'sumo_{name}: the network {path} has no edge {a!r}')
            edges[a] = net.getEdge(a)
            if b is not None and net.hasEdge(b) and net.getEdge(b) not in edges[a].getOutgoing():
                raise SumoError(f'sumo_{name}: edge {a!r} does not lead to {b!r} in {path}')
    acceleration = _acceleration_lane(net, path, scenario)
    ramp_only = [e for e in scenario.ramp_edges if e not in scenario.main_edges]
    ramp_lanes = frozenset([ln.getID() for e in ramp_only for ln in edges[e].getLanes()] + [acceleration.getID()])
    edge_start, edge_lane = {}, {}
    for edge_id, edge in edges.items():
        edge_start[edge_id] = float(edge.getLanes()[0].getShape()[0][0])
        by_side = {ln.getID() in ramp_lanes: ln.getIndex() for ln in edge.getLanes()}
        # an edge with one lane serves whichever side drives on it
        edge_lane[edge_id] = {False: by_side.get(False, by_side.get(True)), True: by_side.get(True, by_side.get(False))}
    merge_edge = acceleration.getEdge()
    main_lane = merge_edge.getLane(edge_lane[merge_edge.getID()][False])
    end = edges[scenario.main_end_edge].getLane(edge_lane[scenario.main_end_edge][False])
    network = RampNetwork(
        path=path, main_route=scenario.main_edges, ramp_route=scenario.ramp_edges, ramp_lanes=ramp_lanes,
        edge_start=edge_start, edge_lane=edge_lane,  # type: ignore[arg-type]  # each side has a lane
        main_center=float(main_lane.getShape()[0][1]), ramp_center=float(acceleration.getShape()[0][1]),
        lane_width=float(acceleration.getWidth()), ramp_start=float(acceleration.getShape()[0][0]),
        ramp_end=float(acceleration.getShape()[-1][0]), main_length=float(end.getShape()[-1][0]))
    _check_layout(network, edges, scenario)
    return network


def _acceleration_lane(net, path: Path, scenario: SumoScenario):
    """Return the acceleration lane of a scenario, checked: it exists, ends hard, and only ramp vehicles may use it."""
    edge_id, index = scenario.acceleration_lane.rsplit('_', 1)
    edge = net.getEdge(edge_id)
    if int(index) >= len(edge.getLanes()) or len(edge.getLanes()) < 2:
        raise SumoError(f'sumo_acceleration_lane: {scenario.acceleration_lane!r} is no lane beside the main road '
                        f'in {path} (its edge must have the acceleration lane and the main lane)')
    lane = edge.getLane(int(index))
    if lane.getOutgoing():
        raise SumoError(f'sumo_acceleration_lane: {lane.getID()} continues onto '
                        f'{lane.getOutgoing()[0].getToLane().getID()} in {path}; it must end hard (no connection)')
    if not lane.allows(RAMP_VCLASS) or lane.allows(MAIN_VCLASS):
        raise SumoError(f'sumo_acceleration_lane: {lane.getID()} must allow vClass {RAMP_VCLASS} (the ramp '
                        f'vehicles) and not {MAIN_VCLASS} (the main road\'s): give it allow="{RAMP_VCLASS}"')
    return lane


def _check_layout(network: RampNetwork, edges: dict, scenario: SumoScenario) -> None:
    """Raise SumoError unless the routes are straight along +x on the built-in world's lane centre lines."""
    width = network.lane_width
    road = RoadConfig(lane_width=width)
    if abs(network.ramp_center - road.ramp_center) > SHAPE_TOLERANCE or \
            abs(network.main_center - road.main_center) > SHAPE_TOLERANCE:
        raise SumoError(f'{network.path}: the acceleration lane and the main lane must run along y = '
                        f'{road.ramp_center:g} and {road.main_center:g} m (lane width {width:g} m), found '
                        f'{network.ramp_center:g} and {network.main_center:g} m')
    main = scenario.main_edges[:scenario.main_edges.index(scenario.main_end_edge) + 1]
    merge_edge = scenario.acceleration_lane.rsplit('_', 1)[0]
    ramp = [e for e in scenario.ramp_edges if e not in scenario.main_edges] + [merge_edge]
    for on_ramp, route, y in ((False, main, road.main_center), (True, ramp, road.ramp_center)):
        for edge_id in route:
            lane = edges[edge_id].getLane(network.edge_lane[edge_id][on_ramp])
            xs, ys = zip(*lane.getShape())
            if any(b < a for a, b in zip(xs, xs[1:])) or max(abs(v - y) for v in ys) > SHAPE_TOLERANCE:
                raise SumoError(f'{network.path}: lane {lane.getID()} must run straight along +x at y = {y:g} m '
                                "(the built-in world's coordinates; see docs/sumo.md)")
            if abs(lane.getWidth() - width) > SHAPE_TOLERANCE:
                raise SumoError(f'{network.path}: lane {lane.getID()} is {lane.getWidth():g} m wide, the '
                                f'acceleration lane {width:g} m: every lane must have the same width')


def write_network(plain_dir: Path, out: Path) -> Path:
    """
    Build a network from plain XML (build_network) and write it without netconvert's header comment.

    That comment holds the date and the input paths: the file a scenario can keep and commit.
    """
    import re

    built = build_network(out.with_name(out.name + '.partial'), plain_dir)
    try:
        text = re.sub(r'<!--.*?-->\s*', '', built.read_text(), count=1, flags=re.S)
        out.write_text(text)
    finally:
        built.unlink()
    return out
