"""The encoder's bytes are pinned: a seeded stream of every command type, built through the
public constructors and encoded by every encode path (``AtEncoder.encode`` with batches of one to
four commands, ``encode_command``, ``wire_args``), hashes to the digest the encoder gave before
its fast paths were reworked (session 4). A change in any byte of any path fails here."""

from __future__ import annotations

import hashlib
import random

import pytest

from ardrone_proto.at import (
    Anim,
    AtCommand,
    AtEncoder,
    Calib,
    Comwdg,
    Config,
    ConfigIds,
    Ctrl,
    Ftrim,
    Led,
    Misc,
    Pcmd,
    PcmdMag,
    Pmode,
    Pwm,
    Ref,
    encode_command,
)
from ardrone_proto.errors import AtEncodeError

# sha256 of _stream(20000) as encoded by the encoder of main at b496c7f (before the rework).
GOLDEN = "c3c53da00ea5479fc3dfffa2d6275b1de7dd09568658b3252e8b2001213bc013"

_CHARS = "".join(chr(c) for c in range(0x20, 0x7F) if chr(c) != '"')  # '%' included: it is escaped


def _fraction(rng: random.Random) -> float:
    u = rng.random()
    if u < 0.1:
        return [0.0, -0.0, 1.0, -1.0, 5e-324, 1 / 3, 0.1][int(rng.random() * 7)]
    if u < 0.2:
        return (rng.random() - 0.5) * 10.0  # clamped to [-1, 1]
    if u < 0.25:
        return float(int(rng.random() * 5) - 2)
    return rng.random() * 2.0 - 1.0


def _int(rng: random.Random, low: int, high: int) -> int:
    return low + int(rng.random() * (high - low + 1))


def _text(rng: random.Random, limit: int = 30) -> str:
    return "".join(_CHARS[int(rng.random() * len(_CHARS))] for _ in range(int(rng.random() * limit)))


def _command(rng: random.Random) -> AtCommand:
    kind = int(rng.random() * 16)
    if kind < 4:
        other = [0, 0, 0, 1, 0xFF, 1 << 30, 0x11540000 & ~(1 << 18)][int(rng.random() * 7)]
        base = rng.random() < 0.8 if other != 0x11540000 & ~(1 << 18) else False
        return Ref(takeoff=rng.random() < 0.5, emergency=rng.random() < 0.2, base_bits=base, other_bits=other)
    if kind < 8:
        flag = [0, 1, 3, _int(rng, -(2**31), 2**31 - 1)][int(rng.random() * 4)]
        if rng.random() < 0.5:
            return Pcmd.progressive(_fraction(rng), _fraction(rng), _fraction(rng), _fraction(rng))
        return Pcmd(flag, _fraction(rng), _fraction(rng), _fraction(rng), _fraction(rng))
    if kind < 11:
        if rng.random() < 0.3:
            return Config("general:navdata_demo", ["TRUE", "FALSE"][int(rng.random() * 2)])
        return Config(_text(rng), _text(rng))
    others: list[AtCommand] = [
        PcmdMag(_int(rng, 0, 7), *(_fraction(rng) for _ in range(6))),
        Ftrim(),
        Calib(_int(rng, 0, 3)),
        ConfigIds(_text(rng, 9), _text(rng, 9), _text(rng, 9)),
        Comwdg(),
        Ctrl(_int(rng, 0, 6), _int(rng, -5, 5)),
        Led(_int(rng, 0, 20), rng.random() * 10.0, _int(rng, 0, 9)),
        Anim(_int(rng, 0, 19), _int(rng, 0, 5000)),
        Pmode(_int(rng, 0, 3)),
        Misc(*(_int(rng, -(2**31), 2**31 - 1) for _ in range(4))),
        Pwm(*(_int(rng, 0, 511) for _ in range(4))),
    ]
    return others[int(rng.random() * len(others))]


def _digest(n: int) -> str:
    rng = random.Random(17)
    h = hashlib.sha256()
    encoders = [AtEncoder(first_seq=1), AtEncoder(first_seq=2**32 - 3000), AtEncoder(max_datagram_bytes=90)]
    done = 0
    while done < n:
        batch = [_command(rng) for _ in range(1 + int(rng.random() * 4))]
        done += len(batch)
        for enc in encoders:
            if enc.next_seq + len(batch) > 2**32:
                enc.reset(1)
            try:
                datagrams = enc.encode(batch)
            except AtEncodeError as exc:  # a CONFIG over the 90-byte limit: the refusal is pinned too
                h.update(f"{type(exc).__name__}: {exc}".encode())
                continue
            h.update(b"|".join(datagrams) + b"#")
        for c in batch:
            seq = int(rng.random() * 2**32)
            h.update(encode_command(c, seq) + c.wire_args().encode("ascii") + b"#")
    return h.hexdigest()


@pytest.mark.timeout(300)
def test_encoded_bytes_match_the_pinned_digest() -> None:
    assert _digest(20000) == GOLDEN
