# The class map of a vision pipeline (class id -> name) and its score threshold in [0, 1].
std_msgs/Header header
vision_msgs/VisionClass[] class_map
float32 threshold
