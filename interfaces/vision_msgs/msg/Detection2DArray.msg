# The 2D detections of one input.
std_msgs/Header header
Detection2D[] detections
