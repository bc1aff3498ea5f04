# ArduPilot Rover followers at 50 Hz (speed set-points over MAVLink, inputs at the
# autopilot's 20 Hz: simulation.sensor.rate_hz 20) behind a leader accelerating to 1 m/s
# (ardupilot_rover_leader.csv: 0 until 2 s, 1 m/s^2 to 1 m/s), 1 cm range noise.
# simulation.vehicle: `ppc identify tests/data/ardupilot-rover-sitl-speed-steps.csv
#   --max-speed 2.5` (second order with a zero, set-point slewed at ~1 m/s^2, stops at a
#   zero set-point; RMS speed error 0.0125 m/s on the ArduPilot Rover SITL trace).
# Design: without feed-forward the funnel term must produce the leader's 1 m/s itself and
#   `ppc tune --rate 20 --v-max 2 --noise 0.01 --margin 0.2` is infeasible (phase margin
#   42 deg < 45 at the widest funnel of this geometry). With cooperative.leader_speed (V2V)
#   the loop only corrects: kp gives a position loop gain of 0.8 1/s at e = 0, phase
#   margin 60 deg at 1.20 rad/s (ppc check's estimate); the predecessor-speed
#   feed-forward was measured string-unstable on this vehicle (funnel lost at 4-7 s with 4
#   followers: the 30% overshoot of each rover adds up); fallback_kp: the same 0.8 1/s.
# Evidence (ppc check, 60 s, 3 seeds, required margin 0.2, config.replace(vehicles=N)):
#   N = 1: OK, funnels held, closest 32.5% of the width from an edge, gaps 2.196..2.657 m, peak 1.03 m/s, at the limit 0.00% of ticks
#   N = 2: OK, funnels held, closest 31.6% of the width from an edge, gaps 2.195..2.657 m, peak 1.03 m/s, at the limit 0.00% of ticks
#   N = 4: OK, funnels held, closest 32.8% of the width from an edge, gaps 2.196..2.657 m, peak 1.03 m/s, at the limit 0.00% of ticks
platoon:
  vehicles: 4
  architecture: pf
  mode: kinematic
  rate_hz: 50
  desired_gap: 2.3
  collision_gap: 0.5
  connectivity_gap: 6.0
funnel:
  rho_inf: 0.15
  decay: 0.5
  m_lower: 1.5
  m_upper: 3.0
gains:
  kp: 0.002
limits:
  output: 2.0
guards:
  max_range: 8.0
  input_timeout: 0.3
simulation:
  duration: 60.0
  leader:
    profile: csv
    path: ardupilot_rover_leader.csv
  initial:
    gaps: 2.3
    speeds: 0.0
  vehicle:
    dead_time: 0.0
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
cooperative:
  leader_speed: 1.0
  fallback: hold
  fallback_kp: 0.8
