# The state of one vehicle at the stamp of the TrafficScene that holds it.
# Road frame: x (position) runs along the main road, y (lateral) across it; SI units throughout.

# lane: the lane the vehicle's centre is in (same values as nidm_ros.sim.config)
uint8 MAIN_LANE=0
uint8 RAMP_LANE=1
# merge_state: the merge decision (same values as nidm_ros.sim.world)
uint8 KEEP_LANE=0   # not (yet) merging
uint8 MERGING=1     # moving laterally into the main lane
uint8 MERGED=2      # done: now on the main lane

int32 id            # vehicle id [-], unique within an episode, >= 0
uint8 lane          # MAIN_LANE or RAMP_LANE [-]
float64 position    # longitudinal position of the vehicle's centre [m]
float64 lateral     # lateral position of the vehicle's centre [m] (ramp centre 1.875, main centre 5.625)
float64 speed       # longitudinal speed [m/s], >= 0
float64 accel       # longitudinal acceleration applied over the last step [m/s^2]
float32 length      # vehicle length [m]
uint8 merge_state   # KEEP_LANE, MERGING or MERGED [-]
