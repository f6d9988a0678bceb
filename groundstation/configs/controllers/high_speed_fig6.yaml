# Controller profile "high_speed_fig6": shortest route time, on the paper's own Fig. 6 model (Table 2 reproduction rows;
# this was "high_speed" while paper_fig6 was the cea2012 mission's design model)
# Schema: groundstation/control/controller.py (ControllerProfile). Tuned with the pure closed loop
# (groundstation/control/closed_loop.py); design model configs/models/paper_fig6.yaml.
# Measured in that harness on cea2012 (simplified model paper_fig6, seeds 1/2/7): d_mean 0.022 m, d_max 0.147-0.152 m,
# route 41.0 s (v_mean 1.39 m/s); square_short 0.036 / 0.108 m / 16.4 s.
version: 1
kind: controller
name: high_speed_fig6
design_model: paper_fig6  # tuned on the paper's Fig. 6 model (Table 2 reproduction)
control_period_s: 0.03      # AT command period of the link (30 ms)
arc_d_m: 0.069             # corner arcs pass this far from the checkpoint (< 0.1 m radius)
planner:
  speed_fraction: 1.0      # of the direction-dependent box speed limit
  accel_fraction: 1.0      # of the direction-dependent box acceleration limit
  turn_accel_fraction: 1.0 # v_turn = sqrt(R * this * min(ax, ay))
  model_accel: true
  model_accel_fraction: 1.0 # of the design model's drive limits (u_max -/+ v) / T
  speed_lag_s: 0.373         # brake earlier by this times the speed
  min_arc_radius_m: 0.1   # sharper corners are pivots through the checkpoint
  pivot_speed_mps: 0.26
  min_turn_speed_mps: 0.1
  start_speed_mps: 0.3
  end_speed_mps: 1.601       # the run ends on entering the last circle
fsm:
  max_cross_track_m: 1.0
  max_behind_m: 1.0
  overshoot_m: 0.3
  settle_radius_m: 0.05
  settle_speed_mps: 0.3
midlevel:
  pos_kp: 1.332             # (m/s) per m of cross-track error
  pos_kd: 0
  pos_ki: 0.0
  cross_speed_max_mps: 0.941
  hover_speed_max_mps: 1.0
  speed_x: {kp: 4, ki: 1.425, kd: 0.0, integral_max_mps: 1.0}
  speed_y: {kp: 4.681, ki: 4, kd: 0.0, integral_max_mps: 1.0}
  derivative_tau_s: 0.1
  linear_fraction: 1.0     # of the map's monotonic speed range
  accel_ff_gain: 0.715       # u += gain * lag * planned acceleration
  command_tau_s: 0.0
  use_map_inverse: true
estimator:
  mocap_std_m: 0.005
  velocity_std_mps: 0.1
  input_std_mps: 0.3
  wind_walk_mps_per_sqrt_s: 0.02
  gate_chi2: 16.0
  reacquire_after: 10
