"""
The ROS 2 nodes: thin adapters between topics and the core.

The nodes are the simulator, predictor, evaluator and replay. Each declares its parameters from a
configuration dataclass (nodes.params), converts messages to core dataclasses (nodes.conversions),
calls the core, and publishes the result.
`ros2 run nidm_ros <name>` runs nidm_ros.nodes.<name>:main.
"""
