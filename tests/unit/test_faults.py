"""FaultyLink: transparent by default, each fault does what it says, same seed -> same result."""

from __future__ import annotations

import math

import pytest

from sim_backend.faults import Blackout, FaultConfig, FaultyLink


def _send_many(link: FaultyLink, n: int, period: float = 0.01) -> None:
    for i in range(n):
        link.send(i.to_bytes(4, "little"), i * period)


def _ids(packets: list[bytes]) -> list[int]:
    return [int.from_bytes(p, "little") for p in packets]


def test_default_is_a_pass_through() -> None:
    link = FaultyLink()
    assert not link.config.enabled
    assert link.next_deadline() == math.inf
    link.send(b"a", 1.0)
    link.send(b"b", 1.0)
    assert link.next_deadline() == 1.0
    assert link.deliver(0.999) == []
    assert link.deliver(1.0) == [b"a", b"b"]
    assert link.counters.delivered == 2


def test_loss_rate_is_close_to_the_setting_and_seeded() -> None:
    def run(seed: int) -> list[int]:
        link = FaultyLink(FaultConfig(loss=0.3), seed=seed)
        _send_many(link, 2000)
        return _ids(link.deliver(100.0))

    a, b, c = run(1), run(1), run(2)
    assert a == b and a != c
    assert 0.25 < 1 - len(a) / 2000 < 0.35
    assert a == sorted(a)  # loss alone never reorders


def test_delay_and_jitter_shift_delivery() -> None:
    link = FaultyLink(FaultConfig(delay_s=0.1, jitter_s=0.02), seed=3)
    link.send(b"x", 1.0)
    due = link.next_deadline()
    assert 1.1 <= due <= 1.12
    assert link.deliver(1.0999) == []
    assert link.deliver(due) == [b"x"]


def test_duplication_and_reordering() -> None:
    dup = FaultyLink(FaultConfig(duplicate=1.0), seed=0)
    _send_many(dup, 5)
    assert _ids(dup.deliver(10.0)) == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]
    reo = FaultyLink(FaultConfig(reorder=0.5, reorder_hold_s=0.05), seed=4)
    _send_many(reo, 200)
    got = _ids(reo.deliver(100.0))
    assert sorted(got) == list(range(200)) and got != list(range(200))
    assert reo.counters.reordered > 50


def test_corruption_flips_exactly_one_bit() -> None:
    link = FaultyLink(FaultConfig(corrupt=1.0), seed=5)
    data = bytes(range(64))
    link.send(data, 0.0)
    (out,) = link.deliver(0.0)
    diff = sum(bin(a ^ b).count("1") for a, b in zip(out, data, strict=True))
    assert diff == 1 and len(out) == len(data)


def test_blackouts_drop_everything_inside_the_window() -> None:
    link = FaultyLink(FaultConfig(blackouts=(Blackout(0.5, 1.0),)), seed=0, epoch=10.0)
    _send_many(link, 30, period=0.05)  # sends at link time -10..-8.55: before the window
    assert len(link.deliver(100.0)) == 30
    for i in range(30):
        link.send(i.to_bytes(4, "little"), 10.0 + i * 0.05)
    got = _ids(link.deliver(100.0))
    assert got == [i for i in range(30) if not 0.5 <= i * 0.05 < 1.0]
    assert link.counters.blacked_out == 10


@pytest.mark.parametrize(
    "kwargs",
    [{"loss": 1.5}, {"loss": -0.1}, {"delay_s": -1.0}, {"jitter_s": math.nan}, {"corrupt": math.inf}],
)
def test_bad_settings_are_rejected(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        FaultConfig(**kwargs)  # type: ignore[arg-type]


def test_blackout_must_end_after_it_starts() -> None:
    with pytest.raises(ValueError, match="end_s"):
        Blackout(2.0, 1.0)
