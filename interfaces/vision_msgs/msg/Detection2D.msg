# One 2D detection: hypotheses, a box and an id kept across messages.
std_msgs/Header header
ObjectHypothesisWithPose[] results
BoundingBox2D bbox
string id
