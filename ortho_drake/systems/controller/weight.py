"""AllocationWeight: the attention level to the allocation weight w (paper eq. 2).

    w = 0                                    if alpha_bar < alpha0
    w = (alpha_bar - alpha0) / (alpha1 - alpha0)   if alpha0 <= alpha_bar <= alpha1
    w = 1                                    if alpha_bar > alpha1

The law is written once (``fixation.allocation_weight``) and runs here as Drake's C++
``SymbolicVectorSystem`` (stateless: w follows alpha within the same step). w is read at
1 kHz by the haptic law, so a Python output would cost a call into Python each millisecond.
"""

from __future__ import annotations

from pydrake import symbolic as sym
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import SymbolicVectorSystem

from ortho_drake.config.scenario import AttentionConfig
from ortho_drake.gaze.fixation import allocation_weight


class AllocationWeight(Diagram):
    """Input ``alpha`` (1, filtered attention level). Output ``w`` (1)."""

    def __init__(self, config: AttentionConfig):
        super().__init__()
        if not config.alpha0 < config.alpha1:
            raise ValueError(f"AllocationWeight: alpha0 = {config.alpha0} must be < alpha1 = "
                             f"{config.alpha1}")
        self.alpha0, self.alpha1 = config.alpha0, config.alpha1
        alpha = sym.Variable("alpha")
        builder = DiagramBuilder()
        law = builder.AddNamedSystem("law", SymbolicVectorSystem(
            input=[alpha], output=[allocation_weight(alpha, self.alpha0, self.alpha1,
                                                     select=sym.if_then_else)]))
        builder.ExportInput(law.get_input_port(), "alpha")
        builder.ExportOutput(law.get_output_port(), "w")
        builder.BuildInto(self)
