"""Gaze as data: the headset sample's layout, fixation segmentation and its filters, eye models,
the scene looked at.
"""
