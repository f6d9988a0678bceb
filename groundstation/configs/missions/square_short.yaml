# A short mission for socket/loopback tests: a 4 m square, back to the start.
version: 1
kind: mission
name: square_short
checkpoints:
  - [0.0, 0.0]
  - [4.0, 0.0]
  - [4.0, 4.0]
  - [0.0, 4.0]
  - [0.0, 0.0]
checkpoint_radius_m: 0.1
altitude_m: 1.0
controller: high_precision
design_model: paper_fig6
safety:
  geofence:
    x_min_m: -2.0
    x_max_m: 6.0
    y_min_m: -2.0
    y_max_m: 6.0
    z_min_m: 0.0
    z_max_m: 2.5
    margin_m: 0.5
mocap:
  source: natnet
  rigid_body_name: ardrone
  axis_convention: y_up
