"""The Diagrams: station, controller and participant joined in a trial; the haptic demo, the
gaze-only pipeline, the emulator; simulating them.
"""
