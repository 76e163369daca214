# The simulator's ground truth for one TrafficScene, on its own topic (/nidm/ground_truth).
# For evaluation only; it has the same stamp, episode and step as the scene it belongs to.

std_msgs/Header header      # stamp and frame_id of the matching TrafficScene
uint32 episode              # TrafficScene.episode [-]
uint32 step                 # TrafficScene.step [-]
DriverTruth[] drivers       # one per vehicle of the scene
