"""The UR5 + Mini40 + drill model: its URDF, generated from the published DH table, and the
kinematic plant parsed from it.
"""
