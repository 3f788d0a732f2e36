"""The high level's balance commands as the whole-body controller takes them (ROS-free).

For the state stamped t the controller uses (:meth:`BalanceInput.reference_at`):

1. the balance command stamped t, when it is there;
2. at a ``balance_period_s`` boundary (t a multiple of it; the high level answers the com state
   of that stamp), none yet: wait for it up to ``balance_wait_s`` wall seconds (lockstep sets a
   long wait, so runs are reproducible; realtime 0);
3. otherwise the newest command before t, propagated to t with theta_ddot held
   (:meth:`~wip_wbc.controllers.BalanceReference.propagate`);
4. unless that command is older than ``balance_timeout_s`` (sim time, t minus its stamp):
   propagating further would drift theta_ref quadratically, so the **stale hold** takes over,
   theta_ref = 0 (the whole-body COM above the axle, no theta_ddot, no spin torque, the
   reference before any command) until a command that fresh comes again.  Entering and leaving
   the hold are reported as transitions, for the node to log and publish.

Before any command (none older than t) the controller runs without one (``reference`` None).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wip_msgs_py.simtime import seconds_to_ns
from wip_msgs_py.sync import StampBuffer

from wip_wbc.controllers import BalanceReference

HISTORY = 256
"""Balance commands kept (by stamp)."""


@dataclass(frozen=True)
class BalanceChoice:
    """What :meth:`BalanceInput.reference_at` decided for one state.

    Attributes:
        reference: the reference to use; None: no command yet (or not ready).
        ready: False while waiting at a boundary (ask again later).
        transition: ``"stale"`` on entering the stale hold, ``"fresh"`` on leaving it, else "".
    """

    reference: BalanceReference | None
    ready: bool
    transition: str = ""


class BalanceInput:
    """The commands received and the choice for each state (module docstring).

    Attributes:
        age_ns: the age of the command used at the last choice (sim time) [ns]; None before.
        stale: the stale hold is on.
        stale_events: times the stale hold engaged.
        waiting_since: wall time [s] the wait at the current boundary began; None when not
            waiting.
    """

    def __init__(self, period_s: float, wait_s: float, timeout_s: float) -> None:
        """``period_s``: the high level's period (0: no boundaries); ``wait_s``: wall seconds
        to wait at a boundary; ``timeout_s`` (> 0): the age that makes a command stale."""
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ValueError(f"balance_timeout_s must be > 0, got {timeout_s}")
        if not (period_s >= 0.0 and wait_s >= 0.0):
            raise ValueError(
                f"balance_period_s and balance_wait_s must be >= 0, got {period_s}, {wait_s}"
            )
        self.period_ns = seconds_to_ns(period_s)
        self.wait_s = float(wait_s)
        self.timeout_ns = seconds_to_ns(timeout_s)
        self.age_ns: int | None = None
        self.stale = False
        self.stale_events = 0
        self.waiting_since: float | None = None
        self._commands = StampBuffer[BalanceReference](HISTORY)

    def __len__(self) -> int:
        """Commands held (at most :data:`HISTORY`)."""
        return len(self._commands)

    def push(self, stamp_ns: int, reference: BalanceReference) -> None:
        """A command received (admitted by the node's stamp rules)."""
        self._commands.push(stamp_ns, reference)

    def reference_at(self, stamp_ns: int, wall_s: float) -> BalanceChoice:
        """The choice for the state stamped ``stamp_ns`` at wall time ``wall_s`` [s]."""
        exact = self._commands.get(stamp_ns)
        if exact is not None:
            return BalanceChoice(exact, True, self._fresh(0))
        if self.period_ns > 0 and stamp_ns % self.period_ns == 0:
            if self.waiting_since is None:
                self.waiting_since = wall_s
            if wall_s - self.waiting_since < self.wait_s:
                return BalanceChoice(None, False)
        latest = self._commands.latest_at_or_before(stamp_ns)
        if latest is None:
            return BalanceChoice(None, True)
        command_ns, command = latest
        age_ns = stamp_ns - command_ns
        if age_ns > self.timeout_ns:
            self.age_ns = age_ns
            entered = not self.stale
            if entered:
                self.stale = True
                self.stale_events += 1
            return BalanceChoice(BalanceReference(), True, "stale" if entered else "")
        return BalanceChoice(command.propagate(age_ns * 1e-9), True, self._fresh(age_ns))

    def answered(self) -> None:
        """The state asked about was ticked: a wait at its boundary is over."""
        self.waiting_since = None

    def waited_s(self, wall_s: float) -> float | None:
        """Wall seconds waited at the current boundary; None when not waiting."""
        return None if self.waiting_since is None else wall_s - self.waiting_since

    def _fresh(self, age_ns: int) -> str:
        """A command at most ``timeout_s`` old is used: the stale hold (if on) ends."""
        self.age_ns = age_ns
        if not self.stale:
            return ""
        self.stale = False
        return "fresh"
