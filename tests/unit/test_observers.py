"""The record fan-out and the bounded queued sink: order kept, drops counted, failures contained."""

from __future__ import annotations

import threading
from collections.abc import Mapping
from typing import Any

from groundstation.observers import QueuedSink, RecordHub


class _Collect:
    def __init__(self) -> None:
        self.records: list[tuple[str, float, Mapping[str, Any]]] = []
        self.closed = False

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        self.records.append((channel, now, payload))

    def close(self) -> None:
        self.closed = True


class _Broken:
    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        raise RuntimeError("observer bug")


def test_hub_fans_out_in_order_and_detaches_a_failing_sink() -> None:
    a, b = _Collect(), _Collect()
    hub = RecordHub([a, _Broken(), b])
    hub.log("/x", 1.0, {"v": 1})
    hub.log("/x", 2.0, {"v": 2})
    assert [r[1] for r in a.records] == [1.0, 2.0] == [r[1] for r in b.records]
    assert len(hub.sinks) == 2 and len(hub.failed) == 1
    hub.close()
    assert a.closed and b.closed


class _Blocking(_Collect):
    def __init__(self) -> None:
        super().__init__()
        self.gate = threading.Event()

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        self.gate.wait(10.0)
        super().log(channel, now, payload)


def test_queued_sink_never_blocks_and_drops_the_oldest() -> None:
    target = _Blocking()
    sink = QueuedSink(target, maxlen=10)
    for i in range(100):  # returns at once although the target is stuck
        sink.log("/x", float(i), {})
    target.gate.set()
    sink.close()
    assert target.closed
    assert sink.dropped >= 89  # at most one record was taken before the gate, 10 stayed queued
    assert target.records[-1][1] == 99.0
    assert sink.dropped + len(target.records) == 100
