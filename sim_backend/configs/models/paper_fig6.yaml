# Simplified AR.Drone model (seed paper Fig. 3) with the LTI values of the paper's Fig. 6 and the
# static maps taken from the steady-state speeds measured on the CEA 2013 data set.
# Schema: sim_backend/models/simplified.py (module docstring).
version: 1
source: >-
  LTI block: seed-paper.md Fig. 6 (CVG-UPM, CEA 2012 identification).
  Static maps: cea-benchmark.md section 1.5, mean of the last 1.5 s of >= 4 s constant-input runs
  of ../shared/data/cea2013/exp_ini_fase1.txt, mirrored to the other sign.
x:  # RefPitch -> vx; vx ~ -f(pitch): nose down (pitch < 0) flies forward
  # knots at the measured command levels (cea-benchmark.md 1.5); 0 -> 0 by symmetry
  map_command:   [-1.0, -0.6, -0.4, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.4, 0.6, 1.0]
  # measured for u < 0 (u=-0.1 -> +0.82 ... -1.0 -> +3.05); u > 0 mirrored ("symmetric for +u")
  map_speed_mps: [3.05, 3.32, 3.01, 2.47, 1.78, 0.82, 0.0, -0.82, -1.78, -2.47, -3.01, -3.32, -3.05]
  K: 0.979          # Fig. 6, (theta, vx) column
  xi: 0.724         # Fig. 6
  wn_radps: 1.79    # Fig. 6
  wz_radps: null    # Fig. 6: "-" (no zero on this axis)
y:  # RefRoll -> vy; vy ~ +g(roll)
  map_command:   [-1.0, -0.9, -0.6, -0.5, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.5, 0.6, 0.9, 1.0]
  # measured for u > 0 (0.1 -> 0.55 ... 1.0 -> 1.90, cea-benchmark.md 1.5); u < 0 odd-symmetric
  map_speed_mps: [-1.90, -2.14, -2.07, -1.85, -1.58, -1.24, -0.55, 0.0, 0.55, 1.24, 1.58, 1.85, 2.07, 2.14, 1.90]
  K: 0.980          # Fig. 6, (phi, vy) column
  xi: 1.35          # Fig. 6
  wn_radps: 0.852   # Fig. 6
  wz_radps: 6.33    # Fig. 6
# Not in the paper (its model is planar); defaults of the schema, stated here for clarity:
vz_time_constant_s: 0.2         # paper 3.1: vertical-speed response 400-500 ms (t90 = 2.3 tau = 0.46 s)
yaw_rate_time_constant_s: 0.2   # paper 3.1: yaw-rate response 400-500 ms
attitude_time_constant_s: 0.1   # paper 3.1: attitude 150-300 ms; cea-benchmark 2.4/2.5 tau 41-65 ms
hover_gain_per_mps: 0.25        # flag-0 hover: ~0.05 rad per m/s; loop gain ~2 with the 8.5 (m/s)/unit map slope
noise:
  speed_std_mps: 0.05           # optical-flow speed; logged vx vs dx/dt differ 0.13 m/s RMS (cea-benchmark 1.5)
  altitude_std_m: 0.01          # ultrasound
  attitude_std_rad: 0.0017      # ~0.1 deg
  yaw_std_rad: 0.0035           # ~0.2 deg
battery:
  initial_percent: 100.0
  flying_pct_per_s: 0.139       # ~12 min per battery (Parrot spec; CEA data "about one battery" in 558 s)
  idle_pct_per_s: 0.005
