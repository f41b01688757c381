"""Per-message send intervals on the simulation clock.

Times are integer microseconds of simulation time, so the schedule is exact
and identical at any speedup. Every interval is rounded to a whole number of
physics steps (the finest time the vehicle can stamp), and due times keep
their phase: a 50 Hz message is due at 0, 20, 40, ... ms whatever happens in
between.
"""

from __future__ import annotations

#: Fastest rate MAV_CMD_SET_MESSAGE_INTERVAL may ask for, Hz.
MAX_RATE_HZ = 1000.0


class MessageScheduler:
    """Which streamed messages are due when.

    Parameters
    ----------
    step_us : int
        Physics step, us; intervals are rounded to multiples of it.
    defaults_hz : dict
        ``{message id: rate in Hz}``; 0 means the message is known (may be
        requested) but not streamed by default.
    """

    def __init__(self, step_us: int, defaults_hz: dict[int, float]):
        if step_us <= 0:
            raise ValueError("step_us must be positive")
        self.step_us = int(step_us)
        self.defaults_hz = dict(defaults_hz)
        self.interval_us: dict[int, int] = {}
        self.next_due_us: dict[int, int] = {}
        for msg_id, hz in self.defaults_hz.items():
            self.set_rate(msg_id, hz, now_us=0)

    def known(self, msg_id: int) -> bool:
        return msg_id in self.defaults_hz

    def _quantise(self, interval_us: float) -> int:
        steps = max(1, round(interval_us / self.step_us))
        return steps * self.step_us

    def set_rate(self, msg_id: int, hz: float, now_us: int) -> None:
        """Stream ``msg_id`` at ``hz`` (0 stops it), first due at the next step."""
        if hz <= 0:
            self.interval_us.pop(msg_id, None)
            self.next_due_us.pop(msg_id, None)
            return
        hz = min(float(hz), MAX_RATE_HZ)
        interval = self._quantise(1e6 / hz)
        self.interval_us[msg_id] = interval
        # keep the phase of the common grid: due at the next multiple of the interval
        self.next_due_us[msg_id] = -(-now_us // interval) * interval

    def set_interval_us(self, msg_id: int, interval_us: int, now_us: int) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 stops, 0 restores the default."""
        if interval_us == -1:
            self.set_rate(msg_id, 0, now_us)
        elif interval_us == 0:
            self.set_rate(msg_id, self.defaults_hz.get(msg_id, 0.0), now_us)
        else:
            self.set_rate(msg_id, 1e6 / interval_us, now_us)

    def get_interval_us(self, msg_id: int) -> int:
        """Interval in us as MESSAGE_INTERVAL reports it: -1 not streamed, 0 unknown."""
        if msg_id in self.interval_us:
            return self.interval_us[msg_id]
        return -1 if msg_id in self.defaults_hz else 0

    def next_due(self) -> int | None:
        """Earliest due time over all streamed messages, us (None if nothing streams)."""
        return min(self.next_due_us.values()) if self.next_due_us else None

    def pop_due(self, now_us: int) -> list[int]:
        """Message ids due at or before ``now_us`` (in id order); advance their due times."""
        due = []
        for msg_id, t in self.next_due_us.items():
            if t <= now_us:
                due.append(msg_id)
                interval = self.interval_us[msg_id]
                skipped = (now_us - t) // interval + 1
                self.next_due_us[msg_id] = t + skipped * interval
        due.sort()
        return due
