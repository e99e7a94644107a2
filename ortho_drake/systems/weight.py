"""AllocationWeight: the attention level to the allocation weight w (paper eq. 2).

    w = 0                                    if alpha_bar < alpha0
    w = (alpha_bar - alpha0) / (alpha1 - alpha0)   if alpha0 <= alpha_bar <= alpha1
    w = 1                                    if alpha_bar > alpha1
"""

from __future__ import annotations

from pydrake.systems.framework import LeafSystem

from ortho_drake.fixation import allocation_weight
from ortho_drake.scenario import AttentionConfig


class AllocationWeight(LeafSystem):
    """Input ``alpha`` (1, filtered attention level). Output ``w`` (1)."""

    def __init__(self, config: AttentionConfig):
        super().__init__()
        if not config.alpha0 < config.alpha1:
            raise ValueError(f"AllocationWeight: alpha0 = {config.alpha0} must be < alpha1 = "
                             f"{config.alpha1}")
        self.alpha0, self.alpha1 = config.alpha0, config.alpha1
        self._alpha = self.DeclareVectorInputPort("alpha", 1)
        self.DeclareVectorOutputPort("w", 1, lambda c, o: o.SetAtIndex(0, allocation_weight(
            float(self._alpha.Eval(c)[0]), self.alpha0, self.alpha1)))
