# A hypothesis with the pose of the object (frame given by the parent message).
ObjectHypothesis hypothesis
geometry_msgs/PoseWithCovariance pose
