"""
Launch the prediction pipeline on a full ROS 2 Jazzy install.

Simulator, predictor and (optionally) the
evaluator recording a bag; the launch ends when the simulator has run its episodes, which stops
the evaluator with SIGINT so it closes the bag with everything it received.

  ros2 launch nidm_ros pipeline_launch.py
  ros2 launch nidm_ros pipeline_launch.py episodes:=5 real_time_factor:=5.0 model:=cvae bag:=recordings/run1
  ros2 launch nidm_ros pipeline_launch.py record:=false episodes:=0      # endless, no recording
  ros2 launch nidm_ros pipeline_launch.py namespace:=car1               # topics under /car1/nidm/
  ros2 launch nidm_ros pipeline_launch.py world:=sumo                   # SUMO's traffic
  ros2 launch nidm_ros pipeline_launch.py world:=sumo sumo_config:=my/ramp.sumocfg  # edges named as the project's

The simulator holds its first scene until the predictor (and, when recording, the evaluator)
subscribe to the scenes and the evaluator to the ground truth, as `nidm demo` does, so the bag
holds every step from the first. Discovery stays on this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless discovery_range:=SUBNET is given.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from nidm_ros.nodes.pipeline import simulator_waits, START_ORDER

ARGUMENTS = {
    'episodes': ('3', 'episodes to simulate (0: until stopped)'),
    'steps': ('200', 'steps per episode (0.1 s each)'),
    'seed': ('0', 'simulator seed'),
    'world': ('builtin', "the simulator's world: builtin or sumo"),
    'sumo_config': ('', "with world:=sumo, a .sumocfg whose network has the project's edge names ('': its own)"),
    'real_time_factor': ('1.0', 'simulated seconds per wall-clock second (0: as fast as possible)'),
    'model': ('nidm', 'shipped model of the predictor: nidm, cvae, mlp, lstm, latent_mlp'),
    'checkpoint': ('', 'checkpoint file instead of the shipped model'),
    'samples': ('20', 'K, sampled futures per vehicle'),
    'horizon_steps': ('50', 'H, predicted steps (5 s)'),
    'record': ('true', 'run the evaluator'),
    'bag': ('', "the evaluator's bag folder ('': recordings/run_<date>_<time>)"),
    'namespace': ('', "namespace of the three nodes and their nidm/ topics ('': /nidm/scene, ...)"),
    'discovery_range': ('LOCALHOST', 'ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes'),
}


def generate_launch_description() -> LaunchDescription:
    """Return the simulator, predictor and evaluator, with the launch arguments above."""
    def argument(name):
        return LaunchConfiguration(name)

    def text(name):  # a string parameter, also when empty (plain YAML would make '' None)
        return ParameterValue(LaunchConfiguration(name), value_type=str)

    def wait(name: str):  # the simulator's wait as nidm demo sets it, by record:= (true/1, as IfCondition)
        recording, otherwise = simulator_waits(True)[name], simulator_waits(False)[name]
        expression = [f"{recording} if '", argument('record'), f"'.strip().lower() in ('true', '1') else {otherwise}"]
        return ParameterValue(PythonExpression(expression), value_type=int)

    namespace = argument('namespace')
    simulator = Node(
        package='nidm_ros', executable='simulator', name='simulator', namespace=namespace, output='screen',
        parameters=[{'world': text('world'), 'sumo_config': text('sumo_config'),
                     'episodes': argument('episodes'), 'steps': argument('steps'), 'seed': argument('seed'),
                     'real_time_factor': argument('real_time_factor'),
                     **{name: wait(name) for name in simulator_waits(True)},
                     'on_finish': 'exit'}])
    predictor = Node(
        package='nidm_ros', executable='predictor', name='predictor', namespace=namespace, output='screen',
        parameters=[{'model': text('model'), 'checkpoint': text('checkpoint'),
                     'samples': argument('samples'), 'horizon_steps': argument('horizon_steps')}])
    evaluator = Node(
        package='nidm_ros', executable='evaluator', name='evaluator', namespace=namespace, output='screen',
        condition=IfCondition(argument('record')),
        parameters=[{'output': text('bag')}])
    return LaunchDescription([
        *[DeclareLaunchArgument(name, default_value=default, description=text)
          for name, (default, text) in ARGUMENTS.items()],
        SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', argument('discovery_range')),
        *[{'evaluator': evaluator, 'predictor': predictor, 'simulator': simulator}[name] for name in START_ORDER],
        # the simulator exits after its last episode: end the launch (SIGINT to the others)
        RegisterEventHandler(OnProcessExit(target_action=simulator,
                                           on_exit=[EmitEvent(event=Shutdown(reason='simulation finished'))])),
    ])
