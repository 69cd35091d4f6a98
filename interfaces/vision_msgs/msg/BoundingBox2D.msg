# A 2D box, possibly rotated about its centre; sizes in pixels (float for sub-pixel).
vision_msgs/Pose2D center
float64 size_x
float64 size_y
