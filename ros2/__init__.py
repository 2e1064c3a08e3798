"""ROS 2 robots over rmw_zenoh: the wire (keys, liveliness tokens, attachment, CDR)."""
