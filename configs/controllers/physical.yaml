# Controller profile "physical": tuned on the physical model (configs/drones/ardrone2_indoor.yaml)
# Schema: groundstation/control/controller.py (ControllerProfile). Tuned with the pure closed loop
# (groundstation/control/closed_loop.py); design model configs/models/paper_fig6.yaml.
# Differs from the simplified-model profiles as the paper's Sect. 5 says: the physical model's static
# map is weaker (quadratic drag), so the profile carries its own map knots below; the filter trusts
# its design model less (input_std_mps 4.0: with 1.0 the mocap gate rejected good fixes).
# Measured on cea2012 (physical model, seeds 1/2/3): d_mean 0.029 m, d_max 0.116-0.118 m,
# route 38.5 s (v_mean 1.48 m/s); square_short 0.034 / 0.237 m / 14.9 s.
version: 1
kind: controller
name: physical
control_period_s: 0.03      # AT command period of the link (30 ms)
arc_d_m: 0.046             # corner arcs pass this far from the checkpoint (< 0.1 m radius)
planner:
  speed_fraction: 0.924      # of the direction-dependent box speed limit
  accel_fraction: 0.82      # of the direction-dependent box acceleration limit
  turn_accel_fraction: 0.773 # v_turn = sqrt(R * this * min(ax, ay))
  model_accel: true
  model_accel_fraction: 0.994 # of the design model's drive limits (u_max -/+ v) / T
  speed_lag_s: 0.279         # brake earlier by this times the speed
  min_arc_radius_m: 0.082   # sharper corners are pivots through the checkpoint
  pivot_speed_mps: 0.499
  min_turn_speed_mps: 0.1
  start_speed_mps: 0.3
  end_speed_mps: 2.367       # the run ends on entering the last circle
fsm:
  max_cross_track_m: 1.0
  max_behind_m: 1.0
  overshoot_m: 0.3
  settle_radius_m: 0.05
  settle_speed_mps: 0.3
midlevel:
  pos_kp: 4             # (m/s) per m of cross-track error
  pos_kd: 1.5
  pos_ki: 0.0
  cross_speed_max_mps: 0.34
  hover_speed_max_mps: 1.0
  speed_x: {kp: 4, ki: 3, kd: 0.0, integral_max_mps: 1.0}
  speed_y: {kp: 4.939, ki: 0, kd: 0.0, integral_max_mps: 1.0}
  derivative_tau_s: 0.1
  linear_fraction: 1.0     # of the map's monotonic speed range
  accel_ff_gain: 0.855       # u += gain * lag * planned acceleration
  command_tau_s: 0.0
  use_map_inverse: true
estimator:
  mocap_std_m: 0.005
  velocity_std_mps: 0.1
  input_std_mps: 4.0
  wind_walk_mps_per_sqrt_s: 0.02
  gate_chi2: 25.0
  reacquire_after: 10
# Static maps of the physical model (configs/drones/ardrone2_indoor.yaml), measured as the
# steady speed after 12 s of a constant command; the simplified design map is 25 % stronger
# and folds back beyond |u| = 0.6, which would cap the braking authority.
map_x_knots:
  map_command: [-1.0, -0.8, -0.6, -0.4, -0.3, -0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.6, 0.8, 1.0]
  map_speed_mps: [3.208, 2.861, 2.473, 2.016, 1.745, 1.422, 0.992, 0.669, 0.0, -0.669, -0.992, -1.422, -1.745, -2.016, -2.473, -2.861, -3.208]
map_y_knots:
  map_command: [-1.0, -0.8, -0.6, -0.4, -0.3, -0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.6, 0.8, 1.0]
  map_speed_mps: [-2.102, -1.875, -1.621, -1.321, -1.144, -0.934, -0.659, -0.462, 0.0, 0.462, 0.659, 0.934, 1.144, 1.321, 1.621, 1.875, 2.102]
