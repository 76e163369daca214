# One snapshot of the ramp-merge traffic: what perception (here the simulator) sees.
# Published by the simulator on /nidm/scene at every simulation step.

std_msgs/Header header   # stamp: simulation time of the snapshot; frame_id: the road frame (e.g. "map")
uint32 episode           # episode index [-], starts at 0; a change marks an episode boundary
uint32 step              # steps since the episode started [-]; 0 is the first scene of an episode
float64 step_duration    # simulation step between scenes [s] (0.1 at 10 Hz)
VehicleState[] vehicles  # every vehicle present, in no particular order
