"""A handle for a Python algorithm object kept in a Drake context's abstract state.

Drake copies abstract state values (pydrake deep-copies Python objects) whenever it prepares an
unrestricted update, which for a gaze pipeline polling at 250 Hz means deep-copying GMM
histories and ray-casting scenes hundreds of times a second. A ``SharedHandle`` copies as
itself: the context holds the algorithm by reference. The systems using it re-create the object
in an initialization event, so every simulation starts from the scenario's state and seed; the
price is that two simulations must not share one context's handle at the same time (each study
worker builds its own Diagram).
"""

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
