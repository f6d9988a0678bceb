from __future__ import annotations

from groundstation.clock import RealClock, SimClock


def test_sim_clock_jumps_to_deadlines_and_never_goes_back() -> None:
    clock = SimClock()
    clock.sleep_until(0.03)
    assert clock.now() == 0.03
    clock.sleep_until(0.01)
    assert clock.now() == 0.03
    assert clock.simulated


def test_real_clock_is_monotonic() -> None:
    clock = RealClock()
    first = clock.now()
    clock.sleep_until(first - 1.0)  # a past deadline returns at once
    assert clock.now() >= first
    assert not clock.simulated
