"""Many trials: virtual participants, the study, sweeps, the fault campaign, where they run and how
their results are kept.
"""
