"""The LeafSystems, by the side of the trial they belong to: station/ (the devices and the
world), controller/ (the paper's control stack), participant/ (the simulated surgeon).
"""
