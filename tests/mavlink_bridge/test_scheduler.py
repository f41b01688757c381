"""Message scheduler: intervals on the simulation clock, quantised to physics steps."""

from mavlink_bridge.scheduler import MessageScheduler


def _run(s: MessageScheduler, until_us: int, step_us: int):
    times = {}
    t = 0
    while t <= until_us:
        for msg_id in s.pop_due(t):
            times.setdefault(msg_id, []).append(t)
        t += step_us
    return times


def test_rates_phase_and_quantisation():
    s = MessageScheduler(5000, {0: 1.0, 30: 50.0, 31: 0.0, 32: 30.0})
    times = _run(s, 1_000_000, 5000)
    assert times[0] == [0, 1_000_000]
    assert times[30] == list(range(0, 1_000_001, 20_000))
    assert 31 not in times                      # known but not streamed
    # 30 Hz = 33.3 ms is rounded to 7 steps of 5 ms = 35 ms
    assert s.interval_us[32] == 35_000 and times[32][:3] == [0, 35_000, 70_000]
    assert s.next_due() == 29 * 35_000           # the 35 ms message comes before the next 20 ms one


def test_set_interval_semantics():
    s = MessageScheduler(5000, {30: 50.0, 31: 0.0})
    s.set_interval_us(30, 5000, now_us=12_345)      # 200 Hz, first at the next 5 ms step
    assert s.interval_us[30] == 5000 and s.next_due_us[30] == 15_000
    s.set_interval_us(30, 100, now_us=20_000)       # faster than a physics step: one step
    assert s.interval_us[30] == 5000
    s.set_interval_us(30, -1, now_us=20_000)        # stop
    assert s.get_interval_us(30) == -1 and 30 not in s.next_due_us
    s.set_interval_us(30, 0, now_us=20_000)         # default again
    assert s.get_interval_us(30) == 20_000
    s.set_interval_us(31, 1_000_000, now_us=2_500_000)
    assert s.next_due_us[31] == 3_000_000
    assert s.get_interval_us(999) == 0              # unknown


def test_late_pop_skips_missed_slots_without_burst():
    s = MessageScheduler(5000, {30: 50.0})
    assert s.pop_due(0) == [30]
    assert s.pop_due(105_000) == [30]               # several slots late: sent once
    assert s.next_due_us[30] == 120_000
