"""Seeded, deterministic network fault injection for the emulator's links.

A :class:`FaultyLink` sits on one direction of one link (AT in, navdata out, mocap out). It is
sans-I/O: ``send(data, now)`` hands it a datagram, ``deliver(now)`` returns what has arrived by
``now``, ``next_deadline()`` says when the next datagram is due. With the default
:class:`FaultConfig` it is a transparent pass-through (every datagram is delivered at the time it
was sent, in order), so the emulator can always route through it.

Every random draw comes from one ``random.Random(seed)`` in the order of ``send`` calls, so the same
seed and the same sequence of sends give the same deliveries, in lockstep or in real time.
"""

from __future__ import annotations

import heapq
import math
import random
from dataclasses import dataclass, field


def _check_rate(name: str, value: float) -> None:
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(f"{name}: must be a probability in [0, 1], got {value!r}")


def _check_duration(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name}: must be a finite duration >= 0 s, got {value!r}")


@dataclass(frozen=True)
class Blackout:
    """A window ``[start_s, end_s)`` of link time during which every datagram sent is lost."""

    start_s: float
    end_s: float

    def __post_init__(self) -> None:
        _check_duration("start_s", self.start_s)
        if not (math.isfinite(self.end_s) and self.end_s > self.start_s):
            raise ValueError(f"end_s: must be after start_s ({self.start_s}), got {self.end_s!r}")

    def covers(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


@dataclass(frozen=True)
class FaultConfig:
    """What goes wrong on a link. All off by default.

    ``loss``, ``duplicate``, ``reorder``, ``corrupt`` are per-datagram probabilities. ``delay_s`` is
    added to every datagram, plus a uniform ``[0, jitter_s]``. A reordered datagram is held an extra
    ``reorder_hold_s`` so later ones overtake it. A corrupted datagram has one random bit flipped.
    ``blackouts`` are in seconds of link time, measured from ``epoch`` (the ``now`` of the link's
    creation in the emulator: 0 in lockstep).
    """

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_hold_s: float = 0.02
    corrupt: float = 0.0
    blackouts: tuple[Blackout, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder", "corrupt"):
            _check_rate(name, getattr(self, name))
        for name in ("delay_s", "jitter_s", "reorder_hold_s"):
            _check_duration(name, getattr(self, name))

    @property
    def enabled(self) -> bool:
        return bool(
            self.loss
            or self.delay_s
            or self.jitter_s
            or self.duplicate
            or self.reorder
            or self.corrupt
            or self.blackouts
        )


@dataclass(frozen=True)
class LinkCounters:
    sent: int
    delivered: int
    lost: int
    blacked_out: int
    duplicated: int
    reordered: int
    corrupted: int


class FaultyLink:
    """One direction of a link with the faults of ``config``; deterministic for a ``seed``."""

    def __init__(self, config: FaultConfig | None = None, seed: int = 0, *, epoch: float = 0.0) -> None:
        self.config = config if config is not None else FaultConfig()
        self.epoch = epoch
        self._rng = random.Random(seed)
        # (due time, arrival order, data): the order breaks ties so equal times stay FIFO.
        self._queue: list[tuple[float, int, bytes]] = []
        self._order = 0
        self._sent = self._delivered = self._lost = self._blacked_out = 0
        self._duplicated = self._reordered = self._corrupted = 0
        self._plain_config: FaultConfig | None = None  # the last config seen without faults

    @property
    def counters(self) -> LinkCounters:
        return LinkCounters(
            sent=self._sent,
            delivered=self._delivered,
            lost=self._lost,
            blacked_out=self._blacked_out,
            duplicated=self._duplicated,
            reordered=self._reordered,
            corrupted=self._corrupted,
        )

    def send(self, data: bytes, now: float) -> None:
        """Hand a datagram to the link at time ``now``."""
        self._sent += 1
        cfg = self.config
        if cfg is not self._plain_config:
            if not cfg.enabled:
                # A config without faults (kept by identity: configs are frozen): queued as is.
                self._plain_config = cfg
            else:
                self._send_faulty(cfg, data, now)
                return
        heapq.heappush(self._queue, (now, self._order, data))
        self._order += 1

    def _send_faulty(self, cfg: FaultConfig, data: bytes, now: float) -> None:
        t_link = now - self.epoch
        if cfg.blackouts and any(b.covers(t_link) for b in cfg.blackouts):
            self._blacked_out += 1
            return
        # Draw every random number every time, so one fault's rate does not shift another's draws.
        rng = self._rng
        random = rng.random
        r_loss = random()
        r_dup = random()
        r_reorder = random()
        r_corrupt = random()
        # uniform(0, j) is 0.0 + (j - 0.0) * random(): exactly j * random(), one draw each.
        j = cfg.jitter_s
        jitter = j * random() if j else 0.0
        dup_jitter = j * random() if j else 0.0
        bit = rng.randrange(max(1, len(data) * 8))
        if r_loss < cfg.loss:
            self._lost += 1
            return
        if r_corrupt < cfg.corrupt and data:
            self._corrupted += 1
            flipped = bytearray(data)
            flipped[bit // 8] ^= 1 << (bit % 8)
            data = bytes(flipped)
        due = now + cfg.delay_s + jitter
        if r_reorder < cfg.reorder:
            self._reordered += 1
            due += cfg.reorder_hold_s
        self._push(due, data)
        if r_dup < cfg.duplicate:
            self._duplicated += 1
            self._push(now + cfg.delay_s + dup_jitter, data)

    def deliver(self, now: float) -> list[bytes]:
        """Datagrams due by ``now``, in order of due time (FIFO among equal times)."""
        out: list[bytes] = []
        while self._queue and self._queue[0][0] <= now:
            out.append(heapq.heappop(self._queue)[2])
        self._delivered += len(out)
        return out

    def deliver_timed(self, now: float) -> list[tuple[float, bytes]]:
        """Like :meth:`deliver`, with each datagram's due time (for event-ordered consumers)."""
        out: list[tuple[float, bytes]] = []
        while self._queue and self._queue[0][0] <= now:
            due, _, data = heapq.heappop(self._queue)
            out.append((due, data))
        self._delivered += len(out)
        return out

    def next_deadline(self) -> float:
        """When the next queued datagram is due; ``math.inf`` if none is queued."""
        return self._queue[0][0] if self._queue else math.inf

    @property
    def queue(self) -> list[tuple[float, int, bytes]]:
        """The live queue, a heap of ``(due time, arrival order, data)``: ``queue[0][0]`` is
        :meth:`next_deadline` when it is not empty (for per-tick callers; do not modify it)."""
        return self._queue

    def __len__(self) -> int:
        return len(self._queue)

    def _push(self, due: float, data: bytes) -> None:
        heapq.heappush(self._queue, (due, self._order, data))
        self._order += 1
