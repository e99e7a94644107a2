"""The station's LeafSystems: the devices and the world, simulated."""
