# A 3D box: the pose of its centre and its full size along its own axes, in metres.
geometry_msgs/Pose center
geometry_msgs/Vector3 size
