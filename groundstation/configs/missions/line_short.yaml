# The shortest useful mission: 2 m forward, 1 m left. Used by the real-socket (--backend sim) tests
# and as a first flight in a new room.
version: 1
kind: mission
name: line_short
checkpoints:
  - [0.0, 0.0]
  - [2.0, 0.0]
  - [2.0, 1.0]
checkpoint_radius_m: 0.1
altitude_m: 1.0
controller: high_precision
design_model: paper_fig6
safety:
  geofence:
    x_min_m: -1.5
    x_max_m: 3.5
    y_min_m: -1.5
    y_max_m: 2.5
    z_min_m: 0.0
    z_max_m: 2.5
    margin_m: 0.5
