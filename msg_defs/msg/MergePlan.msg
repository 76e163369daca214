# The planner's candidate trajectory of the merging vehicle, on which the predictor conditions the
# prediction of the main-road vehicles. A plan with no points withdraws the previous one.
# Point i is the planned state at header.stamp + time_from_start[i]; all arrays have the same length
# except lateral, which may be empty (the vehicle keeps its current lateral position).

std_msgs/Header header        # stamp: time origin of the plan (simulation time); frame_id: the road frame
int32 vehicle_id              # id of the merging vehicle (VehicleState.id) [-]
float64[] time_from_start     # time of each point after header.stamp [s], strictly increasing
float64[] position            # planned longitudinal position of the vehicle's centre [m]
float64[] speed               # planned longitudinal speed [m/s], >= 0
float64[] lateral             # planned lateral position [m], or empty
