# Controller profile "physical": tuned on the physical model (configs/drones/ardrone2_indoor.yaml)
# Schema: groundstation/control/controller.py (ControllerProfile). Design model: the mission's
# (configs/models/cea2013.yaml, the drone identified from the organisers' data) for the LTI lags of
# the planner, the feed-forward and the filter; the static maps are the physical model's own (knots
# below: its map is weaker than the simplified one, quadratic drag), as the paper's Sect. 5 says.
# The filter trusts its design model less (input_std_mps 4.0: with 1.0 the mocap gate rejected
# good fixes). Tuned in the full protocol stack (groundstation.benchmark.run_episode, lockstep,
# 2 mm mocap noise, 30 + [0, 10] ms on AT and navdata); the benchmark's 5 runs on the physical
# model: d_mean 0.025-0.028 m, d_max 0.092-0.097 m, route 36.1-36.2 s (v_mean 1.57-1.58 m/s).
# Session 4 (issue 11): the benchmark's Table 2 `physical` row no longer flies this profile; it flies
# high_speed (one profile per speed mode, the online identification finds the physical plant's gain
# and lag). Kept as the plant-specific reference (`fly --controller physical`), the level the
# speed-mode profile does not reach on this plant (docs/evaluation.md).
version: 1
kind: controller
name: physical
control_period_s: 0.03
arc_d_m: 0.0793
planner: {speed_fraction: 0.9767, accel_fraction: 0.9351, turn_accel_fraction: 0.9598, min_arc_radius_m: 0.0749,
  min_turn_speed_mps: 0.1, pivot_speed_mps: 0.1813, start_speed_mps: 0.3, end_speed_mps: 2.5, speed_lag_s: 0.2359,
  model_accel: true, model_accel_fraction: 1.0}
fsm: {max_cross_track_m: 1.0, max_behind_m: 1.0, overshoot_m: 0.3, settle_radius_m: 0.05, settle_speed_mps: 0.3}
midlevel:
  pos_kp: 3.0543
  pos_kd: 1.1173
  pos_ki: 0.0
  pos_integral_max_mps: 0.3
  cross_speed_max_mps: 0.3303
  hover_speed_max_mps: 1.0
  speed_x: {kp: 4.0, ki: 2.8839, kd: 0.0, integral_max_mps: 1.0}
  speed_y: {kp: 2.7472, ki: 0.4273, kd: 0.0, integral_max_mps: 1.0}
  derivative_tau_s: 0.1
  linear_fraction: 1.0
  command_tau_s: 0.0
  use_map_inverse: true
  accel_ff_gain: 1.0822
  speed_fraction_of_limits: 1.0
estimator: {mocap_std_m: 0.005, velocity_std_mps: 0.1, input_std_mps: 4.0, wind_walk_mps_per_sqrt_s: 0.02, position_walk_m_per_sqrt_s: 0.005,
  initial_position_std_m: 0.2, initial_speed_std_mps: 0.3, initial_wind_std_mps: 0.3, gate_chi2: 25.0, reacquire_after: 10,
  use_velocity: true}
map_x_knots:
  map_command: [-1.0, -0.8, -0.6, -0.4, -0.3, -0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.6, 0.8, 1.0]
  map_speed_mps: [3.208, 2.861, 2.473, 2.016, 1.745, 1.422, 0.992, 0.669, 0.0, -0.669, -0.992, -1.422, -1.745, -2.016,
    -2.473, -2.861, -3.208]
map_y_knots:
  map_command: [-1.0, -0.8, -0.6, -0.4, -0.3, -0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.6, 0.8, 1.0]
  map_speed_mps: [-2.102, -1.875, -1.621, -1.321, -1.144, -0.934, -0.659, -0.462, 0.0, 0.462, 0.659, 0.934, 1.144,
    1.321, 1.621, 1.875, 2.102]
design_model: cea2013
