"""The ground station's Kalman filter as it was before issue 17 (commit 3e934b1), kept verbatim.

It is the slow reference of ``bench/bench_tick.py`` (the baseline tick, measured in the same run)
and of ``tests/unit/test_estimation_equivalence.py`` (the optimised
:mod:`groundstation.estimation` must give the same estimates within a tolerance). Built on
:class:`filterpy.kalman.KalmanFilter`, F/B/Q filled element by element every step and the 2x2
innovation systems solved with ``np.linalg.solve``; the model, the delays and the gating are the
ones documented in :mod:`groundstation.estimation`. Not used by the ground station. One change
since: the session-6 recovery rules (a re-acquisition restarts the filter from the fix; rejected
navdata speeds in a row restart the body speeds), so the two keep implementing one filter.
"""

# Kalman-filter textbook names (F, B, Q, H, R, S, P) are kept upper case on purpose.
# ruff: noqa: N803, N806

from __future__ import annotations

import collections
import math

import numpy as np
import numpy.typing as npt
from filterpy.kalman import KalmanFilter

from groundstation.estimation import EstimatorConfig, EstimatorOutput, StateEstimate
from sim_backend.models.common import saturate_tilt
from sim_backend.models.simplified import AxisDiscretisation, SimplifiedParams, discretise_axis

FloatArray = npt.NDArray[np.float64]
DIM_X = 8
PX, PY, S1X, S2X, S1Y, S2Y, WX, WY = range(DIM_X)


class BaselineEstimator:
    """``step(now, pitch, roll, mocap_xy, velocity_body, yaw) -> StateEstimate`` once per tick.

    ``command_pitch``/``command_roll`` are the PCMD fractions *in effect since the previous step*
    (the ones sent at the previous tick; 0, 0 while the drone hovers on its own).
    """

    def __init__(
        self,
        design_model: SimplifiedParams,
        config: EstimatorConfig,
        dt: float,
        x0_m: float = 0.0,
        y0_m: float = 0.0,
    ) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt: got {dt!r}, expected a positive number")
        self.model = design_model
        self.config = config
        self.dt = dt
        self._disc: dict[float, tuple[AxisDiscretisation, AxisDiscretisation]] = {}
        self.kf = KalmanFilter(dim_x=DIM_X, dim_z=2, dim_u=2)
        self.at_delay_s = 0.0
        self.navdata_delay_s = 0.0
        self.reset(x0_m, y0_m)

    def set_delays(self, at_delay_s: float, navdata_delay_s: float) -> None:
        """The one-way link delays to propagate over (measured or configured; 0: none)."""
        if not (at_delay_s >= 0.0 and navdata_delay_s >= 0.0):
            raise ValueError("delay: expected numbers >= 0 s")
        self.at_delay_s = float(at_delay_s)
        self.navdata_delay_s = float(navdata_delay_s)

    def _initial_diag(self) -> FloatArray:
        cfg = self.config
        ax, ay = self.model.x, self.model.y
        # s1 per m/s of speed is 1/(K wn^2); the initial speed spread maps onto s1.
        s1x_std = cfg.initial_speed_std_mps / (ax.K * ax.wn_radps**2)
        s1y_std = cfg.initial_speed_std_mps / (ay.K * ay.wn_radps**2)
        return np.array(
            [
                cfg.initial_position_std_m**2,
                cfg.initial_position_std_m**2,
                s1x_std**2,
                (s1x_std * ax.wn_radps) ** 2,
                s1y_std**2,
                (s1y_std * ay.wn_radps) ** 2,
                cfg.initial_wind_std_mps**2,
                cfg.initial_wind_std_mps**2,
            ]
        )

    def reset(self, x_m: float = 0.0, y_m: float = 0.0, now: float | None = None) -> None:
        kf = self.kf
        kf.x = np.zeros((DIM_X, 1))
        kf.x[PX, 0], kf.x[PY, 0] = x_m, y_m
        kf.P = np.diag(self._initial_diag())
        self._last_now = now
        self._innov_pos: tuple[float, float] | None = None
        self._innov_vel: tuple[float, float] | None = None
        self._nis_pos: float | None = None
        self._nis_vel: float | None = None
        self.rejected_pos = 0
        self.rejected_vel = 0
        self.mocap_dropouts = 0
        self.reacquisitions = 0
        self._consecutive_rejects = 0
        self._consecutive_vel_rejects = 0
        self._mocap_used = False
        self._t = 0.0 if now is None else now
        # (time sent, pitch, roll) of the commands, and (t, px, py, vbx, vby) of the estimate:
        # enough history for the largest delay the link may have.
        self._commands: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=64)
        self._history: collections.deque[tuple[float, float, float, float, float]] = collections.deque(
            maxlen=64
        )

    def _discretisations(self, dt: float) -> tuple[AxisDiscretisation, AxisDiscretisation]:
        key = round(dt, 6)
        pair = self._disc.get(key)
        if pair is None:
            if len(self._disc) > 32:  # jittery dt must not grow the cache without bound
                self._disc.clear()
            pair = (discretise_axis(self.model.x, key), discretise_axis(self.model.y, key))
            self._disc[key] = pair
        return pair

    def transition(self, dt: float, yaw_rad: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """F, B (per steady-speed input, body x/y) and Q for one step of ``dt`` at heading ``yaw``."""
        dx, dy = self._discretisations(dt)
        kx, ky = self.model.x.K, self.model.y.K
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        # Body-input response columns of each axis: (displacement, s1, s2) per unit input.
        gx = np.array([dx.pb, dx.bd[0], dx.bd[1]])
        gy = np.array([dy.pb, dy.bd[0], dy.bd[1]])
        F = np.eye(DIM_X)
        # LTI states: s' = Ad s + Bd (u + wind_body / K)
        F[S1X, S1X], F[S1X, S2X] = dx.ad[0]
        F[S2X, S1X], F[S2X, S2X] = dx.ad[1]
        F[S1Y, S1Y], F[S1Y, S2Y] = dy.ad[0]
        F[S2Y, S1Y], F[S2Y, S2Y] = dy.ad[1]
        # Body displacement over the step: dpb = Pd s + pb (u + wind_body / K); world = R(yaw) dpb.
        # wind_body = R(-yaw) w  ->  x: c wx + s wy,  y: -s wx + c wy
        wbx = np.array([c, s]) / kx  # body-x LTI input per world wind (wx, wy)
        wby = np.array([-s, c]) / ky
        rot = np.array([[c, -s], [s, c]])
        for row, (rx, ry) in zip((PX, PY), rot, strict=True):
            F[row, S1X] = rx * dx.pd[0]
            F[row, S2X] = rx * dx.pd[1]
            F[row, S1Y] = ry * dy.pd[0]
            F[row, S2Y] = ry * dy.pd[1]
            F[row, WX] = rx * gx[0] * wbx[0] + ry * gy[0] * wby[0]
            F[row, WY] = rx * gx[0] * wbx[1] + ry * gy[0] * wby[1]
        F[S1X, WX], F[S1X, WY] = gx[1] * wbx
        F[S2X, WX], F[S2X, WY] = gx[2] * wbx
        F[S1Y, WX], F[S1Y, WY] = gy[1] * wby
        F[S2Y, WX], F[S2Y, WY] = gy[2] * wby
        # B: columns = body-x and body-y steady-speed inputs.
        B = np.zeros((DIM_X, 2))
        B[PX, 0], B[PY, 0] = c * gx[0], s * gx[0]
        B[PX, 1], B[PY, 1] = -s * gy[0], c * gy[0]
        B[S1X, 0], B[S2X, 0] = gx[1], gx[2]
        B[S1Y, 1], B[S2Y, 1] = gy[1], gy[2]
        # Q: input noise through B (Q = B Σu B^T), wind and position random walks.
        cfg = self.config
        Q = B @ B.T * cfg.input_std_mps**2
        Q[WX, WX] += cfg.wind_walk_mps_per_sqrt_s**2 * dt
        Q[WY, WY] += cfg.wind_walk_mps_per_sqrt_s**2 * dt
        Q[PX, PX] += cfg.position_walk_m_per_sqrt_s**2 * dt
        Q[PY, PY] += cfg.position_walk_m_per_sqrt_s**2 * dt
        return F, B, Q

    def _velocity_h(self) -> FloatArray:
        dx, dy = self._discretisations(self.dt)
        H = np.zeros((2, DIM_X))
        H[0, S1X], H[0, S2X] = dx.c  # v_body_x = C s_x
        H[1, S1Y], H[1, S2Y] = dy.c
        return H

    def _gated_update(self, z: FloatArray, H: FloatArray, R: FloatArray) -> tuple[bool, FloatArray, float]:
        kf = self.kf
        y = z - H @ kf.x  # innovation y = z - H x
        S = H @ kf.P @ H.T + R  # innovation covariance S = H P H^T + R
        nis = float((y.T @ np.linalg.solve(S, y))[0, 0])  # d^2 = y^T S^-1 y
        if self.config.gate_chi2 > 0.0 and nis > self.config.gate_chi2:
            return False, y, nis
        kf.update(z, R=R, H=H)  # K = P H^T S^-1; x = x + K y; P = (I - K H) P (I - K H)^T + K R K^T
        return True, y, nis

    def step(
        self,
        now: float,
        command_pitch: float,
        command_roll: float,
        mocap_xy: tuple[float, float] | None,
        velocity_body: tuple[float, float] | None,
        yaw_rad: float,
        mocap_age_s: float = 0.0,
    ) -> StateEstimate:
        """``mocap_age_s``: how long before ``now`` the fix was taken (its frame time)."""
        kf, cfg = self.kf, self.config
        dt = self.dt if self._last_now is None else now - self._last_now
        self._last_now = now
        self._t = now
        if dt > 0.0:
            # The command given here was sent at the previous step; with an AT delay the one acting
            # now was sent ``at_delay`` earlier.
            self._commands.append((now - dt, command_pitch, command_roll))
            pitch, roll = self._command_at(now - 0.5 * dt - self.at_delay_s)
            F, B, Q = self.transition(dt, yaw_rad)
            kf.predict(u=self._input(pitch, roll), B=B, F=F, Q=Q)  # x = F x + B u;  P = F P F^T + Q
        self._innov_pos = self._innov_vel = None
        self._nis_pos = self._nis_vel = None
        self._mocap_used = False
        if mocap_xy is None and (velocity_body is None or not cfg.use_velocity):
            kf.update(None)  # dropout: the prior is the posterior
        if mocap_xy is None:
            self.mocap_dropouts += 1
        else:
            z = np.array([[mocap_xy[0]], [mocap_xy[1]]])
            if mocap_age_s > 0.0:
                then = self._past(now - mocap_age_s)
                z = z + np.array([[kf.x[PX, 0] - then[0]], [kf.x[PY, 0] - then[1]]])
            H = np.zeros((2, DIM_X))
            H[0, PX] = H[1, PY] = 1.0
            R = np.eye(2) * cfg.mocap_std_m**2
            ok, y, nis = self._gated_update(z, H, R)
            self._innov_pos, self._nis_pos = (float(y[0, 0]), float(y[1, 0])), nis
            if ok:
                self._consecutive_rejects = 0
                self._mocap_used = True
            else:
                self.rejected_pos += 1
                self._consecutive_rejects += 1
                if self._consecutive_rejects >= cfg.reacquire_after:
                    self._reacquire(mocap_xy)
        if velocity_body is not None and cfg.use_velocity:
            z = np.array([[velocity_body[0]], [velocity_body[1]]])
            Hv = self._velocity_h()
            if self.navdata_delay_s > 0.0:
                then = self._past(now - self.navdata_delay_s)
                v_now = Hv @ kf.x
                z = z + np.array([[v_now[0, 0] - then[2]], [v_now[1, 0] - then[3]]])
            R = np.eye(2) * cfg.velocity_std_mps**2
            ok, y, nis = self._gated_update(z, Hv, R)
            self._innov_vel, self._nis_vel = (float(y[0, 0]), float(y[1, 0])), nis
            if ok:
                self._consecutive_vel_rejects = 0
            else:
                self.rejected_vel += 1
                self._consecutive_vel_rejects += 1
                if self._consecutive_vel_rejects >= cfg.reacquire_after:
                    self._reacquire_speed(float(z[0, 0]), float(z[1, 0]))
        x = kf.x[:, 0]
        vb = self._velocity_h() @ kf.x
        self._history.append((now, float(x[PX]), float(x[PY]), float(vb[0, 0]), float(vb[1, 0])))
        return self.estimate(yaw_rad)

    def _input(self, pitch: float, roll: float) -> FloatArray:
        """Map-linearised command: the steady speed each body axis is driven towards."""
        roll, pitch = saturate_tilt(max(-1.0, min(1.0, roll)), max(-1.0, min(1.0, pitch)))
        return np.array([[self.model.x.static_speed(pitch)], [self.model.y.static_speed(roll)]])

    def _command_at(self, t: float) -> tuple[float, float]:
        """The command the drone executes at ``t``: the last one sent at or before it (0, 0 before
        the first)."""
        for t_sent, pitch, roll in reversed(self._commands):
            if t_sent <= t + 1e-9:
                return pitch, roll
        return 0.0, 0.0

    def _past(self, t: float) -> tuple[float, float, float, float]:
        """The filter's (px, py, vbx, vby) at ``t``, interpolated in its history (the oldest one
        before it; the current state when there is no history)."""
        hist = self._history
        if not hist:
            x = self.kf.x[:, 0]
            vb = self._velocity_h() @ self.kf.x
            return float(x[PX]), float(x[PY]), float(vb[0, 0]), float(vb[1, 0])
        if t <= hist[0][0]:
            return hist[0][1:]
        prev = hist[0]
        for rec in hist:
            if rec[0] >= t:
                span = rec[0] - prev[0]
                f = 0.0 if span <= 0.0 else (t - prev[0]) / span
                return tuple(a + f * (b - a) for a, b in zip(prev[1:], rec[1:], strict=True))  # type: ignore[return-value]
            prev = rec
        return hist[-1][1:]

    def ahead(self, yaw_rad: float) -> StateEstimate:
        """The estimate predicted over the AT delay with the commands already sent (the state the
        next command starts acting on); the estimate itself without an AT delay."""
        horizon = self.at_delay_s
        if horizon <= 0.0 or self._last_now is None:
            return self.estimate(yaw_rad)
        x = self.kf.x.copy()
        t, end = self._last_now, self._last_now + horizon
        step = self.dt
        while t < end - 1e-9:
            h = min(step, end - t)
            pitch, roll = self._command_at(t + 0.5 * h - self.at_delay_s)
            F, B, _ = self.transition(h, yaw_rad)
            x = F @ x + B @ self._input(pitch, roll)
            t += h
        return self._estimate_of(x, yaw_rad, self._t + horizon)

    def _reacquire(self, xy: tuple[float, float]) -> None:
        kf = self.kf
        kf.x[PX, 0], kf.x[PY, 0] = xy
        kf.x[WX, 0] = kf.x[WY, 0] = 0.0
        kf.P = np.diag(self._initial_diag())
        self._consecutive_rejects = 0
        self.reacquisitions += 1
        self._mocap_used = True

    def _reacquire_speed(self, vbx: float, vby: float) -> None:
        kf = self.kf
        Hv = self._velocity_h()
        cx, cy = Hv[0, S1X], Hv[1, S1Y]
        kf.x[S1X, 0], kf.x[S2X, 0] = vbx / cx, 0.0
        kf.x[S1Y, 0], kf.x[S2Y, 0] = vby / cy, 0.0
        initial = self._initial_diag()
        for i in (S1X, S2X, S1Y, S2Y):
            kf.P[i, :] = kf.P[:, i] = 0.0
            kf.P[i, i] = initial[i]
        self._consecutive_vel_rejects = 0
        self.reacquisitions += 1

    def estimate(self, yaw_rad: float) -> StateEstimate:
        return self._estimate_of(self.kf.x, yaw_rad, self._t)

    def _estimate_of(self, state: FloatArray, yaw_rad: float, t: float) -> StateEstimate:
        x = state[:, 0]
        dx, dy = self._discretisations(self.dt)
        vbx = dx.c[0] * x[S1X] + dx.c[1] * x[S2X]
        vby = dy.c[0] * x[S1Y] + dy.c[1] * x[S2Y]
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        return StateEstimate(
            t=t,
            x_m=float(x[PX]),
            y_m=float(x[PY]),
            vx_mps=float(c * vbx - s * vby),
            vy_mps=float(s * vbx + c * vby),
            wind_x=float(x[WX]),
            wind_y=float(x[WY]),
            vx_body_mps=float(vbx),
            vy_body_mps=float(vby),
            std_x_m=float(math.sqrt(max(self.kf.P[PX, PX], 0.0))),
            std_y_m=float(math.sqrt(max(self.kf.P[PY, PY], 0.0))),
            mocap_used=self._mocap_used,
        )

    @property
    def output(self) -> EstimatorOutput:
        kf = self.kf
        return EstimatorOutput(
            t=self._t,
            x=tuple(float(v) for v in kf.x[:, 0]),
            P=tuple(tuple(float(v) for v in row) for row in kf.P),
            innovation_pos=self._innov_pos,
            nis_pos=self._nis_pos,
            innovation_vel=self._innov_vel,
            nis_vel=self._nis_vel,
            rejected_pos=self.rejected_pos,
            rejected_vel=self.rejected_vel,
            mocap_dropouts=self.mocap_dropouts,
            reacquisitions=self.reacquisitions,
        )
