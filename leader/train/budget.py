"""A wall-clock budget for training: the run ends by a deadline, its cosine ending with it.

After every step the trainer asks which step is the last that fits. The rate is measured from
the end of the first epoch on, over every step since, and only once a whole epoch has been
timed that way: the first epoch is slower than the others (it builds each scan's neighbour
maps, which later epochs reuse), each epoch ends with a checkpoint, and one epoch alone is
noisy on a shared machine (17-27 s for the same 73 steps in one demo run); a rate taken over
the first step after a checkpoint was about twice too slow. Until then the budget only stops
a run whose deadline has passed. Work that follows training and runs at the machine's speed
(the demo's evaluation) is kept as ``reserve_steps`` steps' worth of the measured time: a
slower machine then keeps more seconds for it. A budget never adds steps: a run that fits
ends where its configuration says, bit for bit as without one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from leader.errors import ConfigError


@dataclass
class TimeBudget:
    """Training, and ``reserve_steps`` steps' worth of time after it, must end by ``deadline``
    (seconds on ``clock``)."""

    deadline: float
    clock: Callable[[], float] = time.monotonic
    reserve_steps: float = 0.0
    _marks: list[tuple[float, int]] = field(default_factory=list, init=False, repr=False)

    @classmethod
    def from_now(cls, seconds: float, clock: Callable[[], float] = time.monotonic
                 ) -> TimeBudget:
        if not seconds > 0:
            raise ConfigError(f"time budget: expected > 0 seconds, got {seconds}")
        return cls(clock() + seconds, clock)

    def mark(self, step: int) -> None:
        """An epoch of this process ended after ``step`` steps (the first two are kept)."""
        if len(self._marks) < 2:
            self._marks.append((self.clock(), step))

    def last_step(self, step: int, planned: int) -> int:
        """The last step that fits, after ``step`` steps of a run planned for ``planned``."""
        now = self.clock()
        if now >= self.deadline:
            return min(planned, step)
        if len(self._marks) < 2:  # no whole epoch timed since the first one
            return planned
        t0, s0 = self._marks[0]
        seconds_per_step = max((now - t0) / max(step - s0, 1), 1e-9)
        fit = math.floor((self.deadline - now) / seconds_per_step - self.reserve_steps)
        return min(planned, step + max(0, fit))
