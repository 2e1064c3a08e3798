"""The robot's body: unicycle kinematics (1) and what the world applies to a command."""
