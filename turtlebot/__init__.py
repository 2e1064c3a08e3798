"""``flexform turtlebot``: a ROS 2 robot base on the rmw_zenoh wire (tests, no robot)."""
