"""Clock grid logic with a fake monotonic source (no real timing assertions)."""

from plc_runtime.core.clock import RealTimeClock, SimClock, lower_timer_slack


class FakeTime:
    """A monotonic ns source that advances ``tick`` per read; sleep adds ``late`` ns."""

    def __init__(self, start: int = 1_000_000_000, tick: int = 1_000, late: int = 0) -> None:
        self.t = start
        self.tick = tick
        self.late = late
        self.sleeps: list[float] = []

    def source(self) -> int:
        self.t += self.tick
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.t += round(seconds * 1e9) + self.late


def make(fake: FakeTime, **kw) -> RealTimeClock:
    clock = RealTimeClock(source=fake.source, sleep=fake.sleep, lower_slack=False, **kw)
    clock.start()
    return clock


def test_wait_until_sleeps_to_spin_margin_then_spins_to_the_deadline():
    fake = FakeTime(tick=1_000)
    clock = make(fake, spin_ns=200_000)
    t = clock.wait_until(10_000_000)
    # one sleep of (remaining - spin): remaining was 10 ms minus one tick read
    assert len(fake.sleeps) == 1
    assert abs(fake.sleeps[0] - (10_000_000 - 1_000 - 200_000) * 1e-9) < 1e-12
    assert 10_000_000 <= t <= 10_000_000 + 3 * 1_000  # spun to it, within a few reads


def test_past_deadline_returns_at_once_without_sleeping():
    fake = FakeTime()
    clock = make(fake)
    fake.t += 50_000_000
    t = clock.wait_until(10_000_000)
    assert fake.sleeps == []
    assert t > 50_000_000


def test_grid_has_no_drift_even_with_late_wakeups_and_work():
    # Each sleep wakes 150 us late (< spin margin 200 us), each scan works 3 ms:
    # the k-th start stays within a few reads of k*T for all k (absolute deadlines).
    fake = FakeTime(tick=500, late=150_000)
    clock = make(fake, spin_ns=200_000)
    period = 10_000_000
    worst = 0
    for k in range(2000):
        start = clock.wait_until(k * period)
        worst = max(worst, start - k * period)
        fake.t += 3_000_000  # the scan's work
    assert worst <= 3 * 500
    # a relative-sleep loop with the same wake-up error would have drifted 2000 * 150 us


def test_late_wakeup_beyond_spin_margin_shows_as_latency_but_not_drift():
    fake = FakeTime(tick=500, late=400_000)
    clock = make(fake, spin_ns=200_000)
    starts = [clock.wait_until(k * 10_000_000) for k in range(100)]
    lat = [s - k * 10_000_000 for k, s in enumerate(starts)]
    assert max(lat[1:]) <= 200_000 + 2 * 500  # 400 us late sleep - 200 us margin
    assert lat[-1] <= lat[1] + 500  # latency does not grow with k


def test_speedup_scales_task_time():
    fake = FakeTime(tick=1)
    clock = make(fake, speedup=10.0, spin_ns=0)
    clock.wait_until(1_000_000_000)  # 1 s of task time = 0.1 s of wall time
    assert abs(sum(fake.sleeps) - 0.1) < 1e-6
    assert 1_000_000_000 <= clock.now_ns() < 1_000_000_000 + 100


def test_sim_clock_jumps_never_goes_back_and_advances():
    c = SimClock()
    assert c.start() == 0 and c.now_ns() == 0
    assert c.wait_until(5) == 5
    c.advance(10)
    assert c.now_ns() == 15
    assert c.wait_until(12) == 15  # already past: stays
    assert c.realtime is False


def test_timer_slack_is_best_effort():
    ok, slack = lower_timer_slack(1)
    assert isinstance(ok, bool)
    assert (slack == 1) if ok else True
    clock = RealTimeClock()
    clock.start()
    info = clock.info()
    assert info["clock"] == "realtime" and info["timer_slack_lowered"] in (True, False)


def test_rt_priority_is_best_effort_and_restored():
    import os

    before = os.sched_getscheduler(0)
    clock = RealTimeClock(rt_priority=1)
    clock.start()
    assert clock.rt_priority_set in (True, False)  # depends on privileges; never raises
    clock.stop()
    assert os.sched_getscheduler(0) == before
