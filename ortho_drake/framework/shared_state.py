"""A handle for a Python algorithm object kept in a Drake context's abstract state.

Drake copies abstract state values (pydrake deep-copies Python objects) whenever it clones a
context or prepares an unrestricted update, which would mean deep-copying GMM histories and
ray-casting scenes. A ``SharedHandle`` copies as itself: the context holds the algorithm by
reference, and the systems' periodic discrete updates (which write only their discrete state)
advance the object in place. The systems using it re-create the object in an initialization
event, so every simulation starts from the scenario's state and seed; the price is that two
simulations must not share one context's handle at the same time (each study worker builds its
own Diagram), and that a saved copy of a context does not hold the object's past."""

from __future__ import annotations

from typing import Any


class SharedHandle:
    """Holds ``obj``; ``copy.copy`` and ``copy.deepcopy`` return the same handle."""

    def __init__(self, obj: Any = None):
        self.obj = obj

    def __copy__(self) -> SharedHandle:
        return self

    def __deepcopy__(self, memo) -> SharedHandle:
        return self
