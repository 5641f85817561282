"""
A timer's periods read from rcl's own schedule: the ones a late call merged, early calls.

rcl moves a timer's next call on by whole periods and skips those already past when a
callback runs late: the skipped periods are the merged ones.  They are read from the
timer's next call time (now plus the time until it) after each call, not from the time
between calls, which counts one merge too many whenever a call runs more than half a
period late and the next one on time.

A call before the time it was due is early: rclpy Jazzy's ``EventsExecutor`` can dispatch
a ready sim-time timer twice when a slow callback and a fast ``/clock`` queue two updates
of it (measured: 66 of 164 calls early at 10x, a timer 1.5 s ahead of the clock).  The
node should then do nothing; the period the early call took from the timer counts as
merged at the next call.
"""

from typing import Optional

from rclpy.clock import Clock
from rclpy.timer import Timer


class TimerPeriods:
    """Count what each call of ``timer`` (on ``clock``) stands for, in whole periods."""

    def __init__(self, timer: Timer, clock: Clock) -> None:
        self._timer = timer
        self._clock = clock
        self._period_ns = max(1, int(timer.timer_period_ns))
        self._next_ns: Optional[int] = None
        self.call()         # the first call's time: a late first call merges too

    def restart(self) -> None:
        """Forget the schedule (time jumped back): the next call reads it afresh, as on time."""
        self._next_ns = None

    def call(self) -> Optional[int]:
        """
        Return the periods the timer skipped before this call, or None if it is early.

        Call it first thing in the timer's callback; a None means: do nothing this time.
        """
        until = self._timer.time_until_next_call()
        if until is None:          # cancelled: nothing to read
            return 0
        now_ns = self._clock.now().nanoseconds
        previous = self._next_ns
        if previous is not None and now_ns < previous:
            return None
        self._next_ns = now_ns + until
        if previous is None:
            return 0
        return max(0, round((self._next_ns - previous) / self._period_ns) - 1)
