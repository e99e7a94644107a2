"""A fixation pipeline in a process of its own, for a run paced at real time.

scikit-learn's GMM refit takes 2-3 ms once a second (up to 10 ms on a busy 2-core PC): inside
the 1 kHz loop's process it is a stall the loop feels in full. A thread of the same process does
not help: the interpreter's lock passes between the two threads by forced switching, and on a
machine whose other core is busy the loop waits for the worker thread to be scheduled (in a
trial with every callback timed, the segmenter's polls took 2-5 ms where they take 0.05 ms). In
a process of its own, at a lower priority (``NICENESS``), the pipeline's work is the operating
system's to schedule beside the loop.

``PipelineProcess.push`` sends a sample and returns at once; ``finished`` hands back, in order,
the classified samples of the pushes that are done (each push's list, as
``FixationPipeline.push`` returns it). The process is started with ``spawn`` (a fork of a
process with Drake's and LCM's threads is not safe) and waited for until its pipeline is made;
``reset`` starts a fresh pipeline in it; it ends when it is closed or its parent goes.
"""

from __future__ import annotations

import multiprocessing
import os

from ortho_drake.config.scenario import SegmenterConfig
from ortho_drake.framework.realtime_scheduling import ordinary_policy
from ortho_drake.gaze.fixation import FixationPipeline

# The pipeline process's niceness above its parent's: when both want a core, the loop gets
# about nine tenths of it (Linux's CFS weights, nice 0 against nice 10).
NICENESS = 10
STARTUP_TIMEOUT = 60.0  # s
READY, RESET = "ready", "reset"


def _serve(connection, config: SegmenterConfig, seed: int) -> None:
    """The process: pushes every sample it receives through its pipeline, in order, and
    sends back each push's list; on ``RESET`` starts a fresh pipeline and says ``READY``; ends
    on ``None`` or when the parent's end closes."""
    ordinary_policy()  # spawned by a loop under SCHED_FIFO it would be ahead of the loop
    os.nice(NICENESS)
    pipeline = FixationPipeline(config, seed)
    connection.send(READY)
    while True:
        try:
            sample = connection.recv()
        except EOFError:
            return
        if sample is None:
            return
        if sample == RESET:
            pipeline = FixationPipeline(config, seed)
            connection.send(READY)
            continue
        connection.send(pipeline.push(*sample))


class PipelineProcess:
    """A ``FixationPipeline(config, seed)`` in a process of its own."""

    def __init__(self, config: SegmenterConfig, seed: int = 0):
        context = multiprocessing.get_context("spawn")
        self.connection, theirs = context.Pipe()
        self.process = context.Process(target=_serve, args=(theirs, config, seed), daemon=True,
                                       name="fixation_pipeline")
        self.process.start()
        theirs.close()
        self.outstanding = 0  # pushes sent whose list has not come back
        # Its start (an interpreter importing numpy and scikit-learn, a second or two of CPU)
        # is waited for here, when the Diagram is built: beside a starting run it jolted the
        # first commands, and inside the run's initialization it aged the first statuses past
        # the safety supervisor's limits.
        self._wait_ready("did not start")

    def _wait_ready(self, what: str) -> None:
        """Waits for ``READY``; results of pushes sent before are dropped."""
        try:
            while self.connection.poll(STARTUP_TIMEOUT):
                if self.connection.recv() == READY:
                    self.outstanding = 0
                    return
        except EOFError:  # it ended (it printed why)
            pass
        self.close()
        raise RuntimeError(f"the fixation pipeline's process {what} within {STARTUP_TIMEOUT} s "
                           f"(exit code {self.process.exitcode})")

    def reset(self) -> None:
        """A fresh pipeline in the same process (a run initialized again); what was sent
        before is dropped."""
        self.connection.send(RESET)
        self._wait_ready("did not start a fresh pipeline")

    def push(self, t: float, direction, valid: bool, label: int = -1) -> None:
        """Sends a sample (``FixationPipeline.push``'s arguments); returns at once."""
        self.connection.send((t, direction, valid, label))
        self.outstanding += 1

    def finished(self, timeout: float = 0.0) -> list:
        """The classified samples of the pushes done by now, in order; the first is waited
        for up to ``timeout`` s. A process that died is said (with its exit code)."""
        out = []
        while self.outstanding and self.connection.poll(timeout if not out else 0.0):
            try:
                out.extend(self.connection.recv())
            except EOFError:
                raise self._ended() from None
            self.outstanding -= 1
        if self.outstanding and not self.process.is_alive():
            raise self._ended()
        return out

    def _ended(self) -> RuntimeError:
        return RuntimeError(f"the fixation pipeline's process ended (exit code "
                            f"{self.process.exitcode})")

    def close(self) -> None:
        """Ends the process."""
        if self.process.is_alive():
            try:
                self.connection.send(None)
            except OSError:
                pass
            self.process.join(timeout=5.0)
            if self.process.is_alive():  # busy past its time: it is ended all the same
                self.process.terminate()
                self.process.join(timeout=5.0)
        self.connection.close()
