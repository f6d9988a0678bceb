"""The runner's record builders (issue 17: built directly, no dataclass walk): the same values as the
generic walk of the objects they read, valid against their channel's schema, and round-tripped
through a written log."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from groundstation.estimation import Estimator, EstimatorConfig
from groundstation.flightlog import (
    CHANNEL_SCHEMAS,
    FlightLogWriter,
    estimate_record,
    from_upper_triangle,
    read_flight_log,
    read_raw_messages,
    to_json_value,
    truth_record,
)
from sim_backend.models.common import TruthState
from sim_backend.models.simplified import load_simplified_params
from sim_backend.shipped import shipped_file

CEA2013 = load_simplified_params(shipped_file("models", "cea2013"))


def _estimator_after_steps() -> tuple[Estimator, object]:
    est = Estimator(CEA2013, EstimatorConfig(), 0.03)
    out = None
    for k in range(1, 30):
        # mocap every other tick (position innovations), navdata velocity every tick
        mocap = (0.01 * k, -0.02 * k) if k % 2 else None
        out = est.step(0.03 * k, -0.1, 0.05, mocap, (0.3, -0.1), 0.2, 0.01)
    assert out is not None
    return est, out


@pytest.mark.timeout(120)
def test_estimate_record_holds_the_filter_state_exactly() -> None:
    estimator, est = _estimator_after_steps()
    record = estimate_record(est, estimator).as_dict()
    jsonschema.validate(record, CHANNEL_SCHEMAS["/estimate"])
    walked = to_json_value(est)
    for name in ("t", "x_m", "y_m", "vx_mps", "vy_mps", "wind_x", "wind_y", "std_x_m", "std_y_m"):
        assert record[name] == walked[name]
    filt = record["filter"]
    assert filt["x"] == estimator.kf.x[:, 0].tolist()
    cov = np.asarray(estimator.kf.P)
    assert filt["P_upper"] == cov[np.triu_indices(cov.shape[0])].tolist()
    # (the filter keeps P symmetric to rounding: the log stores the upper triangle)
    assert np.allclose(np.array(from_upper_triangle(filt["P_upper"])), cov, rtol=1e-9, atol=1e-15)
    assert filt["rejected_pos"] == estimator.rejected_pos


def test_truth_record_is_every_field_in_order() -> None:
    truth = TruthState(*(0.1 * i - 0.55 for i in range(13)))
    record = truth_record(truth)
    assert list(record) == [f.name for f in dataclasses.fields(TruthState)]
    assert record == dataclasses.asdict(truth)
    jsonschema.validate(record.as_dict(), CHANNEL_SCHEMAS["/truth"])
    with pytest.raises(TypeError):  # a record is read-only (the log holds it until its batch is written)
        record["x_m"] = 99.0  # type: ignore[index]

    @dataclasses.dataclass(frozen=True)
    class Wider(TruthState):  # more attributes than the record: only the record's are read
        extra: float = 1.0

    wide = Wider(*(0.0,) * 13)
    assert truth_record(wide) == {f.name: 0.0 for f in dataclasses.fields(TruthState)}


@pytest.mark.timeout(120)
def test_records_round_trip_through_a_log(tmp_path: Path) -> None:
    estimator, est = _estimator_after_steps()
    truth = TruthState(*(0.1 * i + 0.05 for i in range(13)))
    path = tmp_path / "r.mcap"
    with FlightLogWriter(path, start_unix_ns=1_700_000_000_000_000_000) as log:
        log.log("/tick", 0.87, {"t_s": 0.87, "phase": "mission"})
        log.log("/truth", 0.87, truth_record(truth))
        log.log("/estimate", 0.87, estimate_record(est, estimator))
        log.log("/truth", 0.9, truth_record(truth))
    got = list(read_flight_log(path))
    assert [c for c, _, _ in got] == ["/tick", "/truth", "/estimate", "/truth"]
    assert got[1][2] == truth_record(truth)
    assert got[2][2] == estimate_record(est, estimator)  # floats survive exactly
    assert [t for _, t, _ in got] == pytest.approx([0.87, 0.87, 0.87, 0.9], abs=1e-9)
    # The tick's truth and estimate frames share one /tf message; the next truth starts another.
    tfs = [m for m in read_raw_messages(path) if m.topic == "/tf"]
    assert len(tfs) == 2
    assert tfs[0].data.count(b"drone_truth") == 1 and tfs[0].data.count(b"drone_estimate") == 1
