# Controller profile "high_speed": shortest route time
# Schema: groundstation/control/controller.py (ControllerProfile). Design model: the mission's,
# configs/models/cea2013.yaml (the drone identified from the organisers' flight data, issue 5).
# map_y is the identified piecewise-sine regressor of cea2013 (the header of that file): the knot
# map's monotonic branch through the origin ends at 1.63 m/s (it folds back at |u| = 0.3-0.4), which
# capped the planner's y drive; the sine reaches 2.02 m/s. The filter trusts the model less than the
# Fig. 6 profiles (input_std_mps 1.0, gate_chi2 25) so that on the physical plant it keeps accepting
# the mocap fixes instead of drifting into the supervisor's jump gate.
# Tuned in the full protocol stack (groundstation.benchmark.run_episode, lockstep, 2 mm mocap noise,
# 30 + [0, 10] ms on AT and navdata, 15 Hz demo navdata), cea2012 on cea2013; the benchmark's
# 5 runs (`groundstation benchmark --runs 5`): d_mean 0.016-0.018 m, d_max 0.093-0.098 m, route
# 36.3 s (v_mean 1.57 m/s); all 22 robustness cases stable (fast poles 5x zeta 0.3: d_max 0.41 m).
# Harness (groundstation/control/closed_loop.py, no link delay), seeds 1/2/7: 0.015 / 0.082-0.088 m
# / 36.1-36.2 s.
# Session 4 (issue 11): also the profile of the Table 2 `physical` row (the physical model); there the
# online identification (control/adaptation.py: gain and time-constant scale per axis) adapts it.
# Session 6 (issue 11, docs/gain_map.md): once the identification finds an axis slower than the
# design (the physical plant, lag scale 2-3), the position loop is stiffer for the rest of the
# flight (midlevel.slow_*: halfway between this profile's loop and the `physical` profile's,
# pos_kp 1.78, pos_kd 0.56, cross-track authority 0.48 m/s). On cea2013 it never acts (the tuned
# rows fly as before); physical row (3 runs) 0.022 / 0.108 / 1.22 m/s (was 0.047 / 0.129 / 1.18).
# The command-size gain map (adaptation.gain_map_edges) is off: on the evaluation set it cost a
# checkpoint circle and two cases over 0.25 m, and the physical row gained nothing from it.
version: 1
kind: controller
name: high_speed
control_period_s: 0.03
arc_d_m: 0.0464
planner: {speed_fraction: 1.0, accel_fraction: 0.9708, turn_accel_fraction: 1.0, min_arc_radius_m: 0.1076, min_turn_speed_mps: 0.1,
  pivot_speed_mps: 0.3692, start_speed_mps: 0.3, end_speed_mps: 2.5, speed_lag_s: 0.5284, model_accel: true, model_accel_fraction: 1.0}
fsm: {max_cross_track_m: 1.0, max_behind_m: 1.0, overshoot_m: 0.3, settle_radius_m: 0.05, settle_speed_mps: 0.3}
midlevel:
  pos_kp: 0.5
  pos_kd: 0.0
  pos_ki: 0.0
  pos_integral_max_mps: 0.3
  cross_speed_max_mps: 0.6321
  slow_pos_kp: 1.7772
  slow_pos_kd: 0.5586
  slow_cross_speed_max_mps: 0.4812
  hover_speed_max_mps: 1.0
  speed_x: {kp: 4.0, ki: 0.8564, kd: 0.0, integral_max_mps: 1.0}
  speed_y: {kp: 3.3862, ki: 4.0, kd: 0.0, integral_max_mps: 1.0}
  derivative_tau_s: 0.1
  linear_fraction: 1.0
  command_tau_s: 0.0
  use_map_inverse: true
  accel_ff_gain: 0.6936
  speed_fraction_of_limits: 1.0
estimator: {mocap_std_m: 0.005, velocity_std_mps: 0.1, input_std_mps: 1.0, wind_walk_mps_per_sqrt_s: 0.02, position_walk_m_per_sqrt_s: 0.005,
  initial_position_std_m: 0.2, initial_speed_std_mps: 0.3, initial_wind_std_mps: 0.3, gate_chi2: 25.0, reacquire_after: 10,
  use_velocity: true}
# Session 7 (issue 11, docs/physical_row.md): each axis also fits a drag law
# (control/drag_map.py); once the plant is identified slow, an axis whose own time constant is as
# designed flies the fit's static map instead of the design's (the physical plant's y axis, from
# ~25 s). On cea2013 it never acts; physical row (benchmark --runs 3) 0.024 / 0.108 / 1.27 m/s
# (was 0.022 / 0.110 / 1.22).
adaptation: {drag_map: true}
map_y: {amplitude_pos_mps: 2.0209, freq_pos_per_unit: 2.638, amplitude_neg_mps: 2.0349, freq_neg_per_unit: 2.869}
