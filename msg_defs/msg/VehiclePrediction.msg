# K sampled future rollouts of one vehicle over H steps, with the model's attention and IDM
# parameter estimates.
#
# Layout: every K x H array is flattened row-major, sample-major: the value of sample k at step h
# is at index k * steps + h (0 <= k < samples, 0 <= h < steps). Step h is the predicted state at
# scene_stamp + (h + 1) * step_duration; the current state (h = -1) is the one in the scene.
# accel[k*steps + h] is the acceleration applied from step h - 1 to h, i.e. over
# [scene_stamp + h * step_duration, scene_stamp + (h + 1) * step_duration], and the attention at
# the same index is the weight that produced it.
# Per-sample arrays (the IDM parameters) have K entries, index k.
# Models without attention or IDM parameters leave those arrays empty and the summaries zero.

# method: how the rollouts of this vehicle were obtained
uint8 METHOD_MODEL=0            # sampled from the driver model (model_name of the PredictionArray)
uint8 METHOD_PLAN=1             # taken from the merging vehicle's MergePlan (all samples equal)
uint8 METHOD_CONSTANT_SPEED=2   # extrapolated at constant speed (all samples equal)
uint8 METHOD_CONSTANT_ACCEL=3   # extrapolated at constant acceleration, speed floored at 0
uint8 METHOD_SIMULATOR=4        # extrapolated by the simulator's IDM/MOBIL driver with mid-range parameters,
                                # reacting to the predicted cars

int32 NO_VEHICLE=-1             # value of leader_id / merger_id when there is none

int32 vehicle_id         # id of the predicted vehicle (VehicleState.id) [-]
uint8 method             # one of METHOD_* [-]
int32 leader_id          # id of the vehicle ahead in the same lane at the scene, or NO_VEHICLE [-]
int32 merger_id          # id of the on-ramp vehicle that concerns this driver at the scene, or NO_VEHICLE [-]

uint32 samples           # K: number of sampled rollouts [-]
uint32 steps             # H: number of predicted steps per rollout [-]
float64 step_duration    # time between consecutive steps [s]

float32[] position       # K*H longitudinal position of the vehicle's centre [m]
float32[] speed          # K*H longitudinal speed [m/s], >= 0
float32[] accel          # K*H longitudinal acceleration [m/s^2]
float32[] lateral        # K*H lateral position [m], or empty when the vehicle keeps its scene lateral position

float32[] attention_leader   # K*H attention weight on the leader [-], in [0, 1]; empty without attention
float32[] attention_merger   # K*H attention weight on the merger [-], in [0, 1]; leader + merger = 1

float32[] desired_speed  # K desired speed v_des per sample [m/s]; empty without IDM parameters
float32[] time_headway   # K desired time headway T_des per sample [s]
float32[] min_gap        # K minimum gap d_min per sample [m]
float32[] max_accel      # K maximum acceleration a_max per sample [m/s^2]
float32[] max_decel      # K comfortable deceleration b_max per sample [m/s^2], positive

ParameterSummary desired_speed_summary   # over the K samples [m/s]
ParameterSummary time_headway_summary    # [s]
ParameterSummary min_gap_summary         # [m]
ParameterSummary max_accel_summary       # [m/s^2]
ParameterSummary max_decel_summary       # [m/s^2]
