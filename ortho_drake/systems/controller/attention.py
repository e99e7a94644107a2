"""FixationSegmenter and AttentionEstimator: the Drake systems around ``ortho_drake.gaze.fixation``.

Both poll their input at ``SegmenterConfig.poll_rate`` (250 Hz by default, above any headset
rate) and process a sample only when its timestamp is new, so they follow the headset's own
clock (30, 60 or 90 Hz, or a replay's irregular timestamps) and never run on the 1 kHz path.
The estimator polls half a poll period (rounded down to whole milliseconds) after the
segmenter, so it sees each classified sample in the same poll cycle. The GMM refit happens
inside the segmenter's sample event when due (every ``refit_interval`` of sample time).

The segmenter's event filters (``fixation_filters.py``) give a sample's class only once it is
final, so ``classified`` carries samples a little after they came (at most
``FixationPipeline.delays``), sometimes several at once: the segmenter queues them and puts
out one per poll, and since it polls faster than any headset samples the queue stays short.

In a run paced at real time (``background``: real devices) the pipeline runs in a process of
its own (``gaze/pipeline_process.py``): scikit-learn's refit takes 2-3 ms once a second (up to
10 ms on a busy 2-core PC), a stall the 1 kHz loop would otherwise feel in full. A sample is
waited for up to ``PUSH_WAIT`` at the poll that takes it in (a push without a refit is done by
then, so its classes come out at the same poll as in simulation); a push that refits is
collected at the first poll after it is done. The classes are the same, in the same order;
only when they come out differs, by the refit's time. In simulation the pipeline runs inside
the poll, deterministically.
"""

from __future__ import annotations

import collections

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from ortho_drake.config.scenario import AttentionConfig, SegmenterConfig
from ortho_drake.framework.grid_event import declare_grid_update
from ortho_drake.framework.ports import size
from ortho_drake.framework.shared_state import SharedHandle
from ortho_drake.gaze.fixation import INVALID, AttentionLevel, FixationPipeline
from ortho_drake.gaze.pipeline_process import PipelineProcess
from ortho_drake.gaze.scene import is_surgery

# How long (s) a background push is waited for at the poll that takes its sample in: a push
# without a refit takes 0.05-0.1 ms, a refit 2-10 ms.
PUSH_WAIT = 0.0005


class _Queued:
    """The pipeline (a ``FixationPipeline``, or a ``PipelineProcess`` for a background one) and
    the samples finished that are not out yet."""

    def __init__(self, pipeline: FixationPipeline | PipelineProcess):
        self.pipeline = pipeline
        self.queue: collections.deque = collections.deque()
        self.last_in = -np.inf  # timestamp of the last gaze sample taken in


class FixationSegmenter(LeafSystem):
    """Input ``gaze`` (9, from GazeRayCaster). Output ``classified`` (4): [timestamp, class
    (0 fixation, 1 saccade, -1 invalid), label, valid] of the last sample whose class is final
    (valid is 1 for samples gap fill-in filled). With ``background`` the pipeline runs in a
    process of its own (the module docstring), started here (the Diagram's build) and given
    a fresh pipeline when a run initializes."""

    def __init__(self, config: SegmenterConfig, seed: int = 0, background: bool = False):
        super().__init__()
        self.config = config
        self.seed = seed
        self.process = PipelineProcess(config, seed) if background else None
        self._gaze = self.DeclareVectorInputPort("gaze", size("attention.gaze"))
        self._algo = self.DeclareAbstractState(AbstractValue.Make(SharedHandle()))
        self._out = self.DeclareDiscreteState(np.array([-np.inf, INVALID, -1.0, 0.0]))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._reset)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / config.poll_rate, 0.0, self._poll)
        self.DeclareStateOutputPort("classified", self._out)

    def _reset(self, context, state):
        if self.process is not None:
            self.process.reset()
        pipeline = self.process or FixationPipeline(self.config, self.seed)
        state.get_mutable_abstract_state(self._algo).set_value(SharedHandle(_Queued(pipeline)))

    def close(self) -> None:
        """Ends the background pipeline's process, if there is one."""
        if self.process is not None:
            self.process.close()

    def _poll(self, context, discrete_state):
        gaze = self._gaze.Eval(context)
        algo = context.get_abstract_state(self._algo).get_value().obj
        if gaze[0] > algo.last_in:
            algo.last_in = float(gaze[0])
            sample = (float(gaze[0]), gaze[6:9].copy(), bool(gaze[1] > 0.5), int(gaze[2]))
            if self.process is None:
                algo.queue.extend(algo.pipeline.push(*sample))
            else:
                algo.pipeline.push(*sample)
                algo.queue.extend(algo.pipeline.finished(PUSH_WAIT))
        elif self.process is not None:
            algo.queue.extend(algo.pipeline.finished())
        if algo.queue:
            s = algo.queue.popleft()
            discrete_state.set_value(self._out, np.array([s.t, s.cls, s.label, float(s.valid)]))


class AttentionEstimator(LeafSystem):
    """Input ``classified`` (4). Outputs ``alpha`` (1, filtered attention level, eq. 1 + EMA)
    and ``alpha_raw`` (1)."""

    def __init__(self, config: AttentionConfig, segmenter: SegmenterConfig):
        super().__init__()
        self.config = config
        self.max_gap = segmenter.max_gap
        poll_rate = segmenter.poll_rate
        self._in = self.DeclareVectorInputPort("classified", 4)
        self._algo = self.DeclareAbstractState(AbstractValue.Make(SharedHandle()))
        # [last timestamp, alpha_raw, alpha]
        self._out = self.DeclareDiscreteState(np.array([-np.inf, 0.0, 0.0]))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._reset)
        # Half a poll period after the segmenter, rounded down to the 1 ms grid.
        period_ms = round(1000.0 / poll_rate)
        declare_grid_update(self, period_ms, period_ms // 2, self._poll)
        self.DeclareVectorOutputPort("alpha", 1, lambda c, o: o.SetAtIndex(
            0, c.get_discrete_state(self._out).value()[2]), {self.xd_ticket()})
        self.DeclareVectorOutputPort("alpha_raw", 1, lambda c, o: o.SetAtIndex(
            0, c.get_discrete_state(self._out).value()[1]), {self.xd_ticket()})

    def _reset(self, context, state):
        state.get_mutable_abstract_state(self._algo).set_value(
            SharedHandle(AttentionLevel(self.config, self.max_gap)))

    def _poll(self, context, discrete_state):
        t, cls, label, valid = self._in.Eval(context)
        last_t = context.get_discrete_state(self._out).value()[0]
        if not t > last_t:
            return
        algo = context.get_abstract_state(self._algo).get_value().obj
        alpha, alpha_bar = algo.push(float(t), valid > 0.5, cls == 0 and is_surgery(int(label)))
        discrete_state.set_value(self._out, np.array([t, alpha, alpha_bar]))
