"""What the systems are built with: events on the 1 ms grid, algorithm handles in a context, noise
from the seed, the real-time priority of a loop paced at real time."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # A package's public names, imported from their modules on first use
    "exports": (
        "lazy_exports",
    ),
    # Periodic updates whose instants are bitwise the 1 ms systems' instants
    "grid_event": (
        "grid_tick_ms", "declare_grid_update",
    ),
    # Noise drawn from the scenario's seed before the run, played back by Drake's C++
    "noise": (
        "gaussian", "held",
    ),
    # The port contract
    "ports": (
        "Port", "size",
    ),
    # Real-time scheduling (SCHED_FIFO) for the thread of a loop paced at real time
    "realtime_scheduling": (
        "realtime_priority", "ordinary_policy", "RealtimePriorityError",
    ),
    # A handle for a Python algorithm object kept in a Drake context's abstract state
    "shared_state": (
        "SharedHandle",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
