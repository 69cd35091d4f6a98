# One 3D detection: hypotheses with poses, a box and an id kept across messages
#   (the same object in different messages has the same id; may be empty).
std_msgs/Header header
ObjectHypothesisWithPose[] results
BoundingBox3D bbox
string id
