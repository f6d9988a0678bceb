# Controller profile "high_precision_fig6": smallest distance to the route, on the paper's own Fig. 6 model (Table 2 reproduction rows;
# this was "high_precision" while paper_fig6 was the cea2012 mission's design model)
# Schema: groundstation/control/controller.py (ControllerProfile). Tuned with the pure closed loop
# (groundstation/control/closed_loop.py); design model configs/models/paper_fig6.yaml.
# Measured in that harness on cea2012 (simplified model paper_fig6, seeds 1/2/7): d_mean 0.020 m, d_max 0.086-0.089 m,
# route 48.1 s (v_mean 1.18 m/s); square_short 0.021 / 0.085 m / 20.0 s.
version: 1
kind: controller
name: high_precision_fig6
design_model: paper_fig6  # tuned on the paper's Fig. 6 model (Table 2 reproduction)
control_period_s: 0.03      # AT command period of the link (30 ms)
arc_d_m: 0.042             # corner arcs pass this far from the checkpoint (< 0.1 m radius)
planner:
  speed_fraction: 0.833      # of the direction-dependent box speed limit
  accel_fraction: 0.79      # of the direction-dependent box acceleration limit
  turn_accel_fraction: 0.873 # v_turn = sqrt(R * this * min(ax, ay))
  model_accel: true
  model_accel_fraction: 0.951 # of the design model's drive limits (u_max -/+ v) / T
  speed_lag_s: 0.754         # brake earlier by this times the speed
  min_arc_radius_m: 0.035   # sharper corners are pivots through the checkpoint
  pivot_speed_mps: 0.32
  min_turn_speed_mps: 0.1
  start_speed_mps: 0.3
  end_speed_mps: 0.866       # the run ends on entering the last circle
fsm:
  max_cross_track_m: 1.0
  max_behind_m: 1.0
  overshoot_m: 0.3
  settle_radius_m: 0.05
  settle_speed_mps: 0.3
midlevel:
  pos_kp: 0.886             # (m/s) per m of cross-track error
  pos_kd: 0.288
  pos_ki: 0.0
  cross_speed_max_mps: 1.199
  hover_speed_max_mps: 1.0
  speed_x: {kp: 0.706, ki: 0.635, kd: 0.0, integral_max_mps: 1.0}
  speed_y: {kp: 12, ki: 0.257, kd: 0.0, integral_max_mps: 1.0}
  derivative_tau_s: 0.1
  linear_fraction: 1.0     # of the map's monotonic speed range
  accel_ff_gain: 1.035       # u += gain * lag * planned acceleration
  command_tau_s: 0.0
  use_map_inverse: true
estimator:
  mocap_std_m: 0.005
  velocity_std_mps: 0.1
  input_std_mps: 0.3
  wind_walk_mps_per_sqrt_s: 0.02
  gate_chi2: 16.0
  reacquire_after: 10
