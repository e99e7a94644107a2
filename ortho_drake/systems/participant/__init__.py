"""The simulated participant's LeafSystems: hand, eyes, distraction."""
