"""Drivers: the station's device ports backed by real devices (LCM, UDP) instead of models."""
