# A step experiment to identify your own drone's simplified model (seed paper section 3.2), in the
# shape of the CEA identification data: pure pitch steps, then pure roll steps, each level flown once
# positive and once negative (so the drone comes back near its start), every step followed by a
# pause. Fly it, then: groundstation identify FLIGHT.mcap --format flightlog --out configs/models/mine.yaml
#
# Schema (groundstation/identify.py, StepExperiment; loaded by load_step_experiment):
#   version: 1
#   kind: step_experiment        # tells this file apart from route missions (kind: mission)
#   name: <text>
#   altitude_m: 1.0              # take off and hold this altitude (0.3 ... 5 m)
#   settle_s: 5.0                # hover at altitude before the first step
#   sample_period_s: 0.06        # command and log period (the CEA data's 0.06 s)
#   min_step_s: 4.0              # every non-zero step lasts at least this: its last 1.5 s are the
#                                #   steady state the map is built from
#   room: {x_min_m, x_max_m, y_min_m, y_max_m}   # optional free space around the start point; the
#                                #   design model's predicted path must stay inside it
#   design_model: paper_fig6 # predicts the path for the room check
#   steps:                       # flown in order, then the drone hovers and lands
#     - pitch: 0.1               # PCMD fractions in [-1, 1], pitch^2 + roll^2 <= 1;
#       roll: 0.0                #   pitch < 0 = nose down = forward (+x); signs as in the CEA
#                                #   data: vx ~ -f(pitch), vy ~ +g(roll)
#       duration_s: 5.0          # how long the command is held
#       pause_s: 6.0             # then this long with ...
#       pause: zero              # ... a zero tilt command (zero: the drone coasts to rest on its own
#                                #   drag, which the identification needs) or hover (PCMD flag 0:
#                                #   the drone brakes itself; recorded as a zero command)
# The identification needs at least 2 distinct levels per axis with the other axis at zero; more
# levels (up to the saturation, about |u| >= 0.4 on x) give a better map. Levels here stop at 0.3
# so that a 5 s step stays under about 13 m: size `room` to your space and shorten the list if needed.
version: 1
kind: step_experiment
name: identification_steps
altitude_m: 1.0
settle_s: 5.0
sample_period_s: 0.06
min_step_s: 4.0
room: {x_min_m: -15.0, x_max_m: 15.0, y_min_m: -15.0, y_max_m: 15.0}
design_model: paper_fig6
steps:
  # pitch -> vx
  - {pitch: 0.05, roll: 0.0, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: -0.05, roll: 0.0, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: 0.1, roll: 0.0, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: -0.1, roll: 0.0, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: 0.2, roll: 0.0, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: -0.2, roll: 0.0, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: 0.3, roll: 0.0, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: -0.3, roll: 0.0, duration_s: 5.0, pause_s: 8.0, pause: hover}
  # roll -> vy
  - {pitch: 0.0, roll: 0.05, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: 0.0, roll: -0.05, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: 0.0, roll: 0.1, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: 0.0, roll: -0.1, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: 0.0, roll: 0.2, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: 0.0, roll: -0.2, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: 0.0, roll: 0.3, duration_s: 5.0, pause_s: 6.0, pause: zero}
  - {pitch: 0.0, roll: -0.3, duration_s: 5.0, pause_s: 8.0, pause: hover}
