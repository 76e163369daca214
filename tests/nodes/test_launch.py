"""
launch/pipeline_launch.py, evaluated as `ros2 launch` would with the given arguments.

launch and launch_ros cannot be installed from PyPI, so this test loads the launch file against
small stand-ins of the classes it uses: they record the actions and evaluate the substitutions
(LaunchConfiguration, PythonExpression, ParameterValue, IfCondition) the way launch does, so the
node actions, their conditions and the parameter values each node gets can be checked.
"""

import ast
import dataclasses
import importlib.util
from pathlib import Path
import sys
import types

import pytest

from nidm_ros.nodes.evaluator import EvaluatorOptions
from nidm_ros.nodes.params import coerce
from nidm_ros.nodes.predictor import PredictorOptions
from nidm_ros.nodes.simulator import SimulatorOptions
from nidm_ros.prediction.service import PredictorConfig
from nidm_ros.sim.config import ScenarioConfig
from nidm_ros.sumo.config import SumoScenario

ROOT = Path(__file__).resolve().parents[2]
NODE_CONFIGS = {'simulator': ((SimulatorOptions, ''), (ScenarioConfig, ''), (SumoScenario, 'sumo_')),
                'predictor': ((PredictorConfig, ''), (PredictorOptions, '')), 'evaluator': ((EvaluatorOptions, ''),)}
"""Per node, its configuration dataclasses and the prefix of their parameter names."""


def perform(value, arguments):
    """Return a substitution (or a list of them, or plain text) as text, for these launch arguments."""
    if isinstance(value, (list, tuple)):
        return ''.join(perform(v, arguments) for v in value)
    if hasattr(value, 'perform'):
        return value.perform(arguments)
    return value


class Recorded:
    """An action or helper of launch: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class LaunchConfiguration(Recorded):
    def perform(self, arguments):
        return arguments[self.args[0]]


class PythonExpression(Recorded):
    def perform(self, arguments):
        return str(eval(perform(self.args[0], arguments), {}))  # launch evaluates it the same way


class ParameterValue(Recorded):
    def perform(self, arguments):
        text = perform(self.args[0], arguments)
        value_type = self.kwargs.get('value_type')
        return value_type(text) if value_type is not None else text


class IfCondition(Recorded):
    def evaluate(self, arguments):
        text = perform(self.args[0], arguments).strip().lower()
        if text not in ('true', 'false', '1', '0'):
            raise ValueError(f'IfCondition: {text!r}')
        return text in ('true', '1')


def stand_ins() -> dict[str, types.ModuleType]:
    """Modules named as launch's, with the names pipeline_launch.py imports."""
    names = {
        'launch': ['LaunchDescription'],
        'launch.actions': ['DeclareLaunchArgument', 'EmitEvent', 'RegisterEventHandler', 'SetEnvironmentVariable'],
        'launch.conditions': [], 'launch.event_handlers': ['OnProcessExit'], 'launch.events': ['Shutdown'],
        'launch.substitutions': [], 'launch_ros': [], 'launch_ros.actions': ['Node'],
        'launch_ros.parameter_descriptions': [],
    }
    modules = {}
    for module_name, classes in names.items():
        module = types.ModuleType(module_name)
        for name in classes:
            setattr(module, name, type(name, (Recorded,), {}))
        modules[module_name] = module
    modules['launch.conditions'].IfCondition = IfCondition
    modules['launch.substitutions'].LaunchConfiguration = LaunchConfiguration
    modules['launch.substitutions'].PythonExpression = PythonExpression
    modules['launch_ros.parameter_descriptions'].ParameterValue = ParameterValue
    return modules


@pytest.fixture
def description(monkeypatch):
    """Return the LaunchDescription pipeline_launch.py returns (against the stand-ins)."""
    for name, module in stand_ins().items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('pipeline_launch', ROOT / 'launch' / 'pipeline_launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.generate_launch_description()


def started(description, **given):
    """Return executable -> (namespace, {parameter: value}) of every node the launch starts with these arguments."""
    actions = description.args[0]
    arguments = {a.args[0]: a.kwargs['default_value'] for a in actions if type(a).__name__ == 'DeclareLaunchArgument'}
    unknown = set(given) - set(arguments)
    assert not unknown, f'no launch argument {unknown}'
    arguments.update({k: str(v) for k, v in given.items()})
    nodes = {}
    for action in actions:
        if type(action).__name__ != 'Node':
            continue
        condition = action.kwargs.get('condition')
        if condition is not None and not condition.evaluate(arguments):
            continue
        parameters = {}
        for group in action.kwargs.get('parameters', []):
            parameters.update({name: parameter_value(value, arguments) for name, value in group.items()})
        nodes[action.kwargs['executable']] = (perform(action.kwargs.get('namespace', ''), arguments), parameters)
    return nodes


def parameter_value(value, arguments):
    """
    Return a parameter as the node receives it.

    A ParameterValue has its value_type; anything else is text that launch_ros reads as YAML
    ('3' becomes 3, '1.0' 1.0, 'exit' stays text).
    """
    import yaml

    if isinstance(value, ParameterValue):
        return value.perform(arguments)
    if isinstance(value, (int, float, bool)):
        return value
    text = perform(value, arguments)
    return yaml.safe_load(text) if text else text


def configs(executable: str, parameters: dict) -> list:
    """Return the node's configuration dataclasses built from the launch's parameter values, as the node does."""
    built = []
    for cls, prefix in NODE_CONFIGS[executable]:
        fields = {prefix + f.name for f in dataclasses.fields(cls)}
        values = {name[len(prefix):]: coerce(name, getattr(cls(), name[len(prefix):]), value)
                  for name, value in parameters.items() if name in fields}
        config = dataclasses.replace(cls(), **values)
        if hasattr(config, 'validate'):
            config.validate()
        built.append(config)
    return built


def node_executables() -> set[str]:
    """Return the NODES setup.py installs into lib/nidm_ros."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    return next(set(ast.literal_eval(n.value)) for n in tree.body
                if isinstance(n, ast.Assign) and getattr(n.targets[0], 'id', '') == 'NODES')


def test_recording_waits_for_predictor_and_evaluator_so_the_bag_starts_at_step_0(description):
    nodes = started(description)
    assert set(nodes) == {'simulator', 'predictor', 'evaluator'} <= node_executables()
    simulator = nodes['simulator'][1]
    # the predictor and the evaluator subscribe to the scenes, the evaluator to the ground truth
    assert simulator['wait_for_subscribers'] == 2 and simulator['wait_for_ground_truth_subscribers'] == 1
    assert simulator['on_finish'] == 'exit'
    assert nodes['evaluator'][1]['output'] == ''  # a string even when empty (recordings/run_<date>_<time>)


def test_without_recording_the_simulator_waits_for_the_predictor_only(description):
    nodes = started(description, record='false', episodes=0)
    assert set(nodes) == {'simulator', 'predictor'}
    simulator = nodes['simulator'][1]
    assert simulator['wait_for_subscribers'] == 1 and simulator['wait_for_ground_truth_subscribers'] == 0


@pytest.mark.parametrize('given', [{}, {'record': 'False', 'samples': 7, 'real_time_factor': 5.0, 'model': 'cvae',
                                        'bag': 'recordings/run1', 'namespace': 'car1'},
                                   {'world': 'sumo', 'sumo_config': 'my/ramp.sumocfg'}])
def test_every_parameter_is_one_the_node_declares_and_accepts(description, given):
    for executable, (namespace, parameters) in started(description, **given).items():
        fields = {prefix + f.name for cls, prefix in NODE_CONFIGS[executable] for f in dataclasses.fields(cls)}
        assert set(parameters) <= fields, (executable, set(parameters) - fields)
        configs(executable, parameters)  # raises ConfigError for a value the node would refuse
        assert namespace == given.get('namespace', '')


def test_the_world_reaches_the_simulator(description):
    simulator = started(description, world='sumo', sumo_config='my/ramp.sumocfg')['simulator'][1]
    assert (simulator['world'], simulator['sumo_config']) == ('sumo', 'my/ramp.sumocfg')
    assert started(description)['simulator'][1]['sumo_config'] == ''  # the project's own network


def test_the_launch_ends_when_the_simulator_ends_and_keeps_discovery_local(description):
    actions = description.args[0]
    simulator = next(a for a in actions if type(a).__name__ == 'Node' and a.kwargs['executable'] == 'simulator')
    handlers = [a.args[0] for a in actions if type(a).__name__ == 'RegisterEventHandler']
    assert [h.kwargs['target_action'] for h in handlers] == [simulator]
    assert type(handlers[0].kwargs['on_exit'][0].kwargs['event']).__name__ == 'Shutdown'
    environment = {a.args[0]: a.args[1] for a in actions if type(a).__name__ == 'SetEnvironmentVariable'}
    arguments = {a.args[0]: a.kwargs['default_value'] for a in actions if type(a).__name__ == 'DeclareLaunchArgument'}
    assert perform(environment['ROS_AUTOMATIC_DISCOVERY_RANGE'], arguments) == 'LOCALHOST'


def test_nodes_start_in_the_order_nidm_demo_starts_them(description):
    from nidm_ros.nodes.pipeline import START_ORDER

    order = [a.kwargs['executable'] for a in description.args[0] if type(a).__name__ == 'Node']
    assert order == list(START_ORDER) and order[-1] == 'simulator'  # the simulator once the others listen
