# Physical model of the Parrot AR.Drone 2.0 with the indoor hull (seed paper Eq. 1 and section 3.1).
# Loaded by sim_backend.models.physical.load_physical_params; every number says where it comes from.
version: 1
source: >-
  Seed paper sections 2.1 and 3.1 (structure, response times, friction law); masses from the Parrot
  spec (~420 g with indoor hull) and OpenMAS ARdrone.m (0.366 kg bare, 0.436 kg indoor hull);
  friction tuned to the CEA 2013 steady-state speeds (cea-benchmark.md 1.5); controller gains tuned
  in tests/unit/test_models_physical.py to the paper's response times.
mass:  # paper Fig. 4 method: point-mass motors, box body and battery, four hull rings
  motor_kg: 0.045           # estimate: brushless motor + gear + propeller + mount; 4 x 45 g
  arm_m: 0.18               # estimate: centre to motor axis (indoor hull ~0.52 m across, 0.2 m props)
  body_kg: 0.080            # estimate: centre cross, board, cameras, foam
  body_size_m: [0.16, 0.16, 0.04]
  battery_kg: 0.100         # estimate: 1000 mAh 3S LiPo
  battery_size_m: [0.12, 0.045, 0.025]
  hull_kg: 0.060            # indoor hull (OpenMAS: 0.436 - 0.366 = 0.07 kg); total 0.42 kg (Parrot)
  hull_ring_radius_m: 0.11  # rings around the 0.2 m propellers
propulsion:
  # kT: hover at ~233 rad/s per motor (1.03 N each for 0.42 kg); T/W = 2.2 at the maximum speed.
  thrust_coeff_n_per_radps2: 1.9e-5
  torque_coeff_nm_per_radps2: 3.8e-7  # kM/kT = 0.02 m, typical of small fixed-pitch propellers
  motor_time_constant_s: 0.04         # brief/paper 2.1: propeller dynamics, 30-50 ms first order
  motor_speed_max_radps: 350.0        # estimate: ~28500 rpm motor through the 8.75:1 gear = 341 rad/s
  motor_speed_idle_radps: 100.0       # estimate: motors turning on the ground
drag:
  # F = -k |v| v (paper 3.1). Steady speed at full tilt (12 deg): m g tan(0.2094) = k v^2.
  kx_n_s2_per_m2: 0.0855  # gives 3.2 m/s; CEA data saturate at 3.0-3.35 m/s (cea-benchmark.md 1.5)
  ky_n_s2_per_m2: 0.199   # gives 2.1 m/s; CEA data saturate at 2.0-2.15 m/s
  kz_n_s2_per_m2: 0.05    # estimate; vertical speeds stay below 1 m/s
controller:
  attitude:   # paper 3.1: roll/pitch response time 150-300 ms (t90 measured ~0.2 s in the tests)
    kp: 150.0
    ki: 20.0
    kd: 22.0
    integral_limit_rad_s: 0.05
  yaw_rate:   # paper 3.1: yaw-speed response 400-500 ms
    kp: 4.3
    ki: 0.5
    integral_limit: 0.5
  vertical_speed:   # paper 3.1: vertical-speed response 400-500 ms
    kp: 4.3
    ki: 0.5
    integral_limit: 0.5
  hover:   # flag-0 velocity hold; CVG midlevel_autopilot.xml hover PID P 9 deg/(m/s), I 1.8 (cea-benchmark 2.6)
    kp_rad_per_mps: 0.157
    ki_rad_per_m: 0.0314
  altitude_cap_gain_per_s: 2.0   # approach control:altitude_max softly
gravity_mps2: 9.81
noise:
  speed_std_mps: 0.05     # optical flow (cea-benchmark 1.5: logged vx vs dx/dt 0.13 m/s RMS incl. lag)
  altitude_std_m: 0.01    # ultrasound
  attitude_std_rad: 0.0017
  yaw_std_rad: 0.0035
battery:
  initial_percent: 100.0
  flying_pct_per_s: 0.139 # ~12 min per battery (Parrot spec)
  idle_pct_per_s: 0.005
