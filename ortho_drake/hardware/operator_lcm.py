"""The operator's console over LCM: ``lcmt_operator_command`` to the station's
``operator.reset`` port (1 for one poll period after each reset request, else 0; the station
polls every ``safety.period``, in phase with the supervisor, which so sees every request), and
the sender that ``ortho-drake reset`` uses. Messages that do not decode are counted
(``counts``: good, bad)."""

from __future__ import annotations

import math
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm
from pydrake.systems.framework import LeafSystem

from ortho_drake.config.scenario import OperatorConfig
from ortho_drake.hardware.lcmtypes.ortho_drake_lcm import lcmt_operator_command
from ortho_drake.hardware.raw_lcm import DECODE_ERRORS, RawLcmMessage, check_lcm


class OperatorReceiver(LeafSystem):
    """Input ``operator_message`` (RawLcmMessage of ``lcmt_operator_command``), read every
    ``period``. State outputs ``reset`` (1) and ``counts`` (2: good, bad)."""

    def __init__(self, period: float):
        super().__init__()
        self._message = self.DeclareAbstractInputPort("operator_message",
                                                      AbstractValue.Make(RawLcmMessage()))
        self._reset = self.DeclareDiscreteState(np.zeros(1))
        self._counts = self.DeclareDiscreteState(np.zeros(2))
        self._seen = self.DeclareDiscreteState(np.zeros(1))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._poll)
        self.DeclareStateOutputPort("reset", self._reset)
        self.DeclareStateOutputPort("counts", self._counts)

    def _poll(self, context, discrete_state):
        message = self._message.Eval(context)
        seen = context.get_discrete_state(self._seen).value()[0]
        if message.serial == seen:
            # No new request: the pulse, if one was on, ends; nothing else changes (most polls:
            # nothing written, as the 500 Hz loop would feel it).
            if context.get_discrete_state(self._reset).value()[0] != 0.0:
                discrete_state.set_value(self._reset, [0.0])
            return
        good, bad = context.get_discrete_state(self._counts).value()
        reset = 0.0
        try:
            reset = 1.0 if lcmt_operator_command.decode(message.data).reset else 0.0
            good += 1
        except DECODE_ERRORS:
            bad += 1
        discrete_state.set_value(self._reset, [reset])
        discrete_state.set_value(self._seen, [message.serial])
        discrete_state.set_value(self._counts, [good, bad])


def send_reset(config: OperatorConfig, lcm: DrakeLcm | None = None) -> None:
    """Publishes one reset request."""
    message = lcmt_operator_command()
    message.utime = int(math.floor(time.time() * 1e6))
    message.reset = True
    if lcm is None:  # the console's own: it must not claim a reset it could not send
        check_lcm(config.lcm_url, "hardware.operator.lcm_url")
        lcm = DrakeLcm(config.lcm_url)
    lcm.Publish(config.channel, message.encode())
