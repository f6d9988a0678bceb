"""The console's picture of the flight, built from the runner's records (no sockets, time given)."""

from __future__ import annotations

import pytest

from ardrone_proto.constants import ArdroneState, CtrlState
from groundstation.console.model import ConsoleModel, state_bits


def test_rates_positions_and_instruments_from_records() -> None:
    model = ConsoleModel()
    for i in range(100):  # 1 s of 100 Hz mocap and 15 Hz navdata
        t = i * 0.01
        model.log("/mocap", t, {"x_m": t, "y_m": -t, "z_m": 1.0, "valid": True, "t_rx": t})
        if i % 7 == 0:
            state = int(ArdroneState.FLY | ArdroneState.NAVDATA_DEMO)
            model.log(
                "/navdata",
                t,
                {
                    "state": state,
                    "flight_state": int(CtrlState.FLYING),
                    "battery_percent": 87,
                    "theta_rad": -0.1,
                    "phi_rad": 0.0,
                    "psi_rad": 0.0,
                    "altitude_m": 1.02,
                    "vx_mps": 1.0,
                    "vy_mps": 0.0,
                },
            )
    model.log("/estimate", 0.99, {"x_m": 0.98, "y_m": -0.98, "vx_mps": 0.6, "vy_mps": -0.8, "filter": {}})
    snap = model.snapshot()
    assert snap["position_m"] == pytest.approx([0.99, -0.99, 1.0])
    assert snap["mocap_hz"] == pytest.approx(100.0, abs=2.0)
    assert snap["navdata_hz"] == pytest.approx(15.0, abs=1.0)
    assert snap["mocap_age_s"] == pytest.approx(0.0)
    assert snap["speed_mps"] == pytest.approx(1.0)
    assert snap["battery_percent"] == 87
    assert snap["flight_state"] == "FLYING"
    assert snap["state_bits"] == ["FLY", "NAVDATA_DEMO"]
    assert snap["attitude_deg"]["pitch"] == pytest.approx(-5.7296, abs=1e-3)


def test_phase_events_and_the_failsafe_banner() -> None:
    model = ConsoleModel()
    model.log("/events", 1.0, {"time_s": 1.0, "source": "phase", "kind": "mission", "detail": "airborne"})
    assert model.snapshot()["phase"] == "mission"
    model.log("/events", 2.0, {"time_s": 2.0, "source": "safety", "kind": "HOLD", "detail": "mocap stale"})
    snap = model.snapshot()
    assert snap["banner"] == "HOLD" and snap["failsafe"] is None
    model.log("/events", 3.0, {"time_s": 3.0, "source": "safety", "kind": "LAND", "detail": "fence"})
    snap = model.snapshot()
    assert snap["banner"] == "LAND"
    assert snap["failsafe"] == {"time_s": 3.0, "action": "LAND", "reasons": ["fence"]}
    model.log("/events", 4.0, {"time_s": 4.0, "source": "safety", "kind": "CONTINUE", "detail": "recovered"})
    assert model.snapshot()["banner"] is None
    assert [e["seq"] for e in model.snapshot(events_after=2)["events"]] == [3, 4]


def test_reference_and_plan_from_the_controller_output() -> None:
    model = ConsoleModel()
    model.log("/operator", 1.0, {"phase": "mission", "fsm_state": "straight", "truth": [1.0, 2.0, 1.0]})
    model.log("/estimate", 1.0, {"x_m": 1.0, "y_m": 2.0, "vx_mps": 0.0, "vy_mps": 0.0})
    model.log(
        "/references",
        1.0,
        {"dx_ref": 0.5, "dy_ref": -0.25, "vx_plan": 3.0, "vy_plan": 4.0, "segment_index": 2},
    )
    snap = model.snapshot()
    assert snap["reference_m"] == pytest.approx([1.5, 1.75])
    assert snap["planned_speed_mps"] == pytest.approx(5.0)
    assert snap["segment_index"] == 2 and snap["fsm_state"] == "straight"
    assert snap["truth_m"] == [1.0, 2.0, 1.0]


def test_state_bits_names() -> None:
    assert state_bits(int(ArdroneState.EMERGENCY | ArdroneState.FLY)) == ["FLY", "EMERGENCY"]
    assert state_bits(0) == []
