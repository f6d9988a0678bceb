# Controller profile "high_precision": smallest distance to the route (d_mean) at v_mean >= 1.5 m/s
# Schema: groundstation/control/controller.py (ControllerProfile). Design model: the mission's,
# configs/models/cea2013.yaml (the drone identified from the organisers' flight data, issue 5);
# map_y is its piecewise-sine regressor (see high_speed.yaml for why), the filter as high_speed.
# Tuned in the full protocol stack (groundstation.benchmark.run_episode, lockstep, 2 mm mocap noise,
# 30 + [0, 10] ms on AT and navdata, 15 Hz demo navdata), cea2012 on cea2013; the benchmark's
# 5 runs: d_mean 0.011-0.012 m, d_max 0.095-0.098 m, route 37.0 s (v_mean 1.54 m/s); all 22
# robustness cases stable. speed_y.kp 3.4 and pos_kp 1.0 (the search's 4.6 / 1.65 gave 0.011 /
# 0.096 m) keep the 5x fast-pole plant (zeta 0.3) stable: with them it circled checkpoint 4.
# Session 3 (issue 11): accel_fraction, turn_accel_fraction and model_accel_fraction raised to 1.0
# on the tuning rows (seeds of `benchmark --runs 2`: v_mean 1.489 -> 1.503-1.507 m/s, d_max 0.095-0.099 m).
# The online gain identification (control/adaptation.py, defaults) is on.
# With 200 Hz full navdata (RunnerOptions(navdata_mode="full")) d_max rises to 0.100-0.101 m.
version: 1
kind: controller
name: high_precision
control_period_s: 0.03
arc_d_m: 0.0484
planner: {speed_fraction: 1.0, accel_fraction: 1.0, turn_accel_fraction: 1.0, min_arc_radius_m: 0.1022, min_turn_speed_mps: 0.1,
  pivot_speed_mps: 0.3551, start_speed_mps: 0.3, end_speed_mps: 2.5, speed_lag_s: 0.5284, model_accel: true, model_accel_fraction: 1.0}
fsm: {max_cross_track_m: 1.0, max_behind_m: 1.0, overshoot_m: 0.3, settle_radius_m: 0.05, settle_speed_mps: 0.3}
midlevel:
  pos_kp: 1.0
  pos_kd: 0.0
  pos_ki: 0.0
  pos_integral_max_mps: 0.3
  cross_speed_max_mps: 0.6321
  hover_speed_max_mps: 1.0
  speed_x: {kp: 4.0, ki: 0.0151, kd: 0.0, integral_max_mps: 1.0}
  speed_y: {kp: 3.4, ki: 4.0, kd: 0.0, integral_max_mps: 1.0}
  derivative_tau_s: 0.1
  linear_fraction: 1.0
  command_tau_s: 0.0
  use_map_inverse: true
  accel_ff_gain: 1.208
  speed_fraction_of_limits: 1.0
estimator: {mocap_std_m: 0.005, velocity_std_mps: 0.1, input_std_mps: 1.0, wind_walk_mps_per_sqrt_s: 0.02, position_walk_m_per_sqrt_s: 0.005,
  initial_position_std_m: 0.2, initial_speed_std_mps: 0.3, initial_wind_std_mps: 0.3, gate_chi2: 25.0, reacquire_after: 10,
  use_velocity: true}
map_y: {amplitude_pos_mps: 2.0209, freq_pos_per_unit: 2.638, amplitude_neg_mps: 2.0349, freq_neg_per_unit: 2.869}
