# A 2D position and orientation (theta in radians).
vision_msgs/Point2D position
float64 theta
