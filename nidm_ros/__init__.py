"""nidm_ros: the Neural Intelligent Driver Model as a ROS 2 prediction service."""

__version__ = '0.1.0'
