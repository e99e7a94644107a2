"""Real-time scheduling for the thread that runs a loop paced at real time (Linux SCHED_FIFO).

Under Linux's ordinary scheduler a 1 kHz loop shares its core with whatever else is runnable.
In a shared-setting hardware trial against the emulator on 2 cores, the chunks of the loop that
overran had waited 3-8 ms in the run queue (the thread's ``/proc/.../schedstat``), behind the
emulator and the fixation pipeline's process, with a core idle on average; beside a study the
loop fell seconds behind. A thread under SCHED_FIFO runs as soon as it is runnable, ahead of
every ordinary task (``sched(7)``), and Linux keeps 5 % of each second for the ordinary tasks
(``/proc/sys/kernel/sched_rt_runtime_us``), so a loop that falls behind cannot lock the machine.

``realtime_priority(p)`` is a context manager: inside it the calling thread (only it: threads
and processes started before keep their policy) runs under SCHED_FIFO at priority ``p``; after
it, under the policy it had. ``p = 0`` changes nothing. A thread may raise its policy only with
CAP_SYS_NICE (root has it) or an RLIMIT_RTPRIO of at least ``p`` (``setrlimit(2)``; set for a
group in ``/etc/security/limits.conf``); without either it raises ``RealtimePriorityError``,
saying which limit and how to grant it.
"""

from __future__ import annotations

import contextlib
import os
import resource
import sys
from collections.abc import Iterator

FIELD = "hardware.realtime_priority"
MAX_PRIORITY = 99  # Linux's SCHED_FIFO priorities are 1..99 (sched_get_priority_max)


class RealtimePriorityError(RuntimeError):
    """The operating system did not give the loop's thread the real-time policy asked for."""


def _refusal(priority: int, why: str) -> RealtimePriorityError:
    return RealtimePriorityError(
        f"{FIELD} = {priority}: {why}; grant it (for a user: a line '@realtime - rtprio "
        f"{MAX_PRIORITY}' in /etc/security/limits.conf, the user in the group 'realtime', and "
        f"a new login; or run as root) or set {FIELD}: 0 to run under the ordinary scheduler")


@contextlib.contextmanager
def realtime_priority(priority: int) -> Iterator[None]:
    """The calling thread under SCHED_FIFO at ``priority`` (1-99) inside the block (0: as it
    is); its previous policy after."""
    if priority == 0:
        yield
        return
    if not 1 <= priority <= MAX_PRIORITY:
        raise RealtimePriorityError(f"{FIELD} = {priority}: must be 0 (off) or a SCHED_FIFO "
                                    f"priority in 1..{MAX_PRIORITY}")
    if not hasattr(os, "sched_setscheduler"):
        raise _refusal(priority, f"this platform ({sys.platform}) has no SCHED_FIFO")
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
        raise _refusal(priority, f"the operating system refused SCHED_FIFO at priority "
                                 f"{priority}: this user has no CAP_SYS_NICE and its "
                                 f"RLIMIT_RTPRIO is {soft}") from None
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy, param)


def ordinary_policy() -> None:
    """Puts the calling process back under the ordinary scheduler (a process started by a
    real-time thread inherits its policy; work that must yield to the loop calls this)."""
    if hasattr(os, "sched_setscheduler") and os.sched_getscheduler(0) != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
