# The predictions of every predicted vehicle of one TrafficScene (one message per scene).
# Published by the predictor on /nidm/predictions, QoS reliable, keep-last 1.
# Like Autoware's PredictedObjects, the header keeps the input scene's stamp and frame, so a
# consumer places step h of a prediction at header.stamp + (h + 1) * step_duration.

std_msgs/Header header                 # stamp and frame_id copied from the TrafficScene
builtin_interfaces/Time scene_stamp    # stamp of the TrafficScene the prediction was computed from (equal to
                                       # header.stamp; kept so that relays that restamp the header lose nothing)
uint32 episode                         # TrafficScene.episode of that scene [-]
uint32 step                            # TrafficScene.step of that scene [-]
string model_name                      # driver model, e.g. "nidm", "idm", "cidm"
string model_version                   # version or checkpoint identifier of the model
float64 compute_time                   # wall-clock time from receiving the scene to publishing this [s]
VehiclePrediction[] predictions        # one per predicted vehicle
