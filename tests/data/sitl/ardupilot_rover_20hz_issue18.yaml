# config/ardupilot_rover_20hz.yaml as shipped before issue 18 (commit 01cbc60), kept as test data:
# it passed ppc check on its own model and failed on ArduPilot Rover SITL (2 followers: follower 2
# lost its funnel; 4 followers: followers 3 and 4, also with --no-reverse). Leader path changed.
# ArduPilot Rover followers at 20 Hz (speed set-points over MAVLink; inputs at the
# autopilot's 20 Hz: simulation.sensor.rate_hz 20) behind a leader accelerating to 1 m/s
# (ardupilot_rover_leader.csv: standing for 15 s, then 1 m/s^2 to 1 m/s), 1 cm range noise.
# simulation.vehicle: `ppc identify tests/data/ardupilot-rover-sitl-speed-steps.csv
#   --max-speed 2.5` (second order with a zero, set-point slewed at ~1 m/s^2, stops at a
#   zero set-point; RMS speed error 0.0125 m/s on the ArduPilot Rover SITL trace).
# Without feed-forward the funnel term must produce the leader's 1 m/s itself and `ppc
#   tune` is infeasible on this vehicle (phase margin 42 deg < 45 at the widest funnel of
#   this geometry). cooperative.leader_speed_weight (V2V) carries the leader's speed; the
#   predecessor's speed instead was measured string-unstable (funnel lost at 4-7 s with 4
#   followers: each rover's 30% overshoot adds up). fallback_kp: the same 0.8 1/s loop on
#   the wide fallback funnel (the default 20 destabilises this vehicle at start-up).
# The leader starts only once the funnels have converged (on the emulated ArduPilot the nodes
#   engage in GUIDED seconds before the leader moves): the rover's ~1 m/s^2 set-point slew then
#   lags the leader's ramp, which a narrow steady funnel cannot absorb. The earlier 0.091 m
#   design, tuned with the leader starting 2 s after engagement, lost its funnel 6 s after
#   engaging in hil_tests/mavlink/test_mavlink_ardupilot_config.py; this one is tuned on the
#   late start (leader_accel feed-forward of 0.5 or 1 s did not change the result).
# simulation.vehicle.dead_time 0.1 s is not the rover's: it is the MAVLink path (a streamed
#   sample up to one period old, the set-point applied one autopilot step later). Without it
#   the 0.85 m design held in simulation but oscillated and lost follower 4's funnel at 38 s
#   on the emulated ArduPilot; with it, rho_inf = 1.28 m, and 1, 2, 4 followers hold there for
#   60 s (hil_tests/mavlink/test_mavlink_ardupilot_config.py).
# ppc check evidence (75 s, 3 seeds, margin 0.2; N via config.replace(vehicles=N)):
#   N = 1: OK, closest 59.1%, gaps 2.061..2.824 m, peak 1.36 m/s
#   N = 2: OK, closest 58.6%, gaps 2.035..2.816 m, peak 1.33 m/s
#   N = 4: OK, closest 49.1%, gaps 1.974..2.820 m, peak 1.34 m/s
# Made by: ppc tune config/ardupilot_rover_20hz.yaml --rate 20 --v-max 2 --noise 0.01 --margin 0.2
# Tuned by `ppc tune` for 20 Hz from config/ardupilot_rover_20hz.yaml.
# Design rules: kp = 0.13576, position loop 0.7441 1/s
# Evidence (simulated at 20 Hz, required margin 0.2):
#   seed 1: funnels held, closest 50.3% of the width from an edge, peak |output| 1.336 m/s (at the limit on 0.00% of ticks), gaps 1.981..2.82 m
#   seed 2: funnels held, closest 49.1% of the width from an edge, peak |output| 1.326 m/s (at the limit on 0.00% of ticks), gaps 1.974..2.808 m
#   seed 3: funnels held, closest 50.2% of the width from an edge, peak |output| 1.339 m/s (at the limit on 0.00% of ticks), gaps 1.981..2.81 m
platoon:
  vehicles: 4
  architecture: pf
  mode: kinematic
  rate_hz: 20.0
  desired_gap: 2.3
  collision_gap: 0.5
  connectivity_gap: 6.0
funnel:
  rho_inf: 1.2814453125
  decay: 0.5
  m_lower: 1.5
  m_upper: 3.0
gains:
  kp: 0.13576030261854363
  kv: 1.0
limits:
  output: 2.0
guards:
  max_range: 8.0
  input_timeout: 0.3
simulation:
  duration: 75.0
  leader:
    profile: csv
    path: issue18_leader.csv
  initial:
    gaps: 2.3
    speeds: 0.0
  vehicle:
    dead_time: 0.1
    response: second
    natural_frequency: 1.425
    damping: 0.5173
    lead_time: 0.7865
    max_accel: 0.9975
    max_decel: 0.9971
    stop_at_zero: true
    max_speed: 2.5
  sensor:
    rate_hz: 20
    noise: 0.01
    max_range: 8.0
cooperative:
  leader_speed_weight: 1.0
  fallback: hold
  fallback_kp: 0.8
