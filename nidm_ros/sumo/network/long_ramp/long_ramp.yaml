# ROS parameters that map the long-ramp network (long_ramp.net.xml) for the simulator node:
#   ros2 run nidm_ros simulator --ros-args --params-file nidm_ros/sumo/network/long_ramp/long_ramp.yaml \
#       -p sumo_config:=nidm_ros/sumo/network/long_ramp/long_ramp.sumocfg
# sumo_config is given on the command line: a path in this file would be relative to where the node starts.
/**:
  ros__parameters:
    world: sumo
    sumo_main_edges: [highway, weave, highway_after, beyond]
    sumo_ramp_edges: [onramp, weave, highway_after, beyond]
    sumo_acceleration_lane: weave_0
    sumo_main_end_edge: highway_after
