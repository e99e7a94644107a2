"""The real devices: drivers behind the station's ports, their LCM types, the UR5 link, the
emulator's drake-ur-driver, F/T calibration.
"""
