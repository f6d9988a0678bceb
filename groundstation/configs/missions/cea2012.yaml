# The CEA 2012 benchmark route ("trayecto original", 56.92 m): start (0,0) then six targets.
# A target counts as reached when the drone is within 0.1 m of it (the benchmark's `radio`).
version: 1
kind: mission
name: cea2012
checkpoints:
  - [0.0, 0.0]
  - [12.0, 0.0]
  - [12.0, 5.0]
  - [7.0, -5.0]
  - [-1.0, 4.0]
  - [-6.0, -5.0]
  - [-2.0, 0.0]
checkpoint_radius_m: 0.1
altitude_m: 1.0
limits:
  vx_max_mps: 3.3
  vy_max_mps: 2.2
  ax_max_mps2: 2.0
  ay_max_mps2: 0.9
controller: high_precision
# The drone identified from the organisers' flight data (issue 5); paper_fig6 is the paper's model.
design_model: cea2013
drone:
  euler_angle_max_rad: 0.2094
  control_vz_max_mps: 0.7
  control_yaw_radps: 1.745
  altitude_max_m: 3.0
safety:
  geofence:
    # The route spans x [-6, 12], y [-5, 5]; 2 m of room on every side for overshoot.
    x_min_m: -8.0
    x_max_m: 14.0
    y_min_m: -7.0
    y_max_m: 7.0
    z_min_m: 0.0
    z_max_m: 3.0
    margin_m: 0.5
mocap:
  source: natnet
  rigid_body_name: ardrone
  axis_convention: y_up
