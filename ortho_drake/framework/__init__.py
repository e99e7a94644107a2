"""What the systems are built with: events on the 1 ms grid, algorithm handles in a context, noise
from the seed.
"""
