"""The two machines' kinematics: the UR5 (forward, inverse) and the omega.3's delta."""
