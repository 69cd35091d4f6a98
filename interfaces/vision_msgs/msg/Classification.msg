# Class probabilities for one input, without a position.
std_msgs/Header header
ObjectHypothesis[] results
