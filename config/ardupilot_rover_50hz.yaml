# The 20 Hz rover config (ardupilot_rover_20hz.yaml: every comment there applies) for a 50 Hz
# node; the autopilot's inputs stay at 20 Hz (simulation.sensor.rate_hz 20). Not run on SITL:
# the 0.12 s dead time was fitted with a 20 Hz node.
# Made by: ppc tune config/ardupilot_rover_50hz.yaml --rate 50 --v-max 2 --noise 0.01 --margin 0.4
#   (rho_inf 1.26 m, kp 0.0639307: position loop 0.3645 1/s, 0.5 x the fastest the rules allow),
#   then widened for the rovers' radio as the 20 Hz config: rho_inf 1.9 m, kp from the design
#   rules at 1.9 on the same level (the loop at e = 0 unchanged), the range_rate fallback over
#   0.2 s, and 0.2 s of the leader's acceleration as the 20 Hz config (0.5 lost 1 of 300 on a
#   fresh seed: follower 4 at its lower edge). With the hold fallback rovers.yaml stopped at run
#   1 (held by 0.1 %, under the 5 % required); rho_inf 1.5 m held by 6.3 % on a second seed.
# ppc check (50 Hz, margin 0.4): seeds 1-3 held, closest 67.5-68.4 % of the width from an edge,
#   peak |output| 1.43-1.45 m/s; with 50 ms more dead time 67.7-68.6 %, gaps 1.99..2.79 m.
platoon:
  vehicles: 4
  architecture: pf
  mode: kinematic
  rate_hz: 50.0
  desired_gap: 2.3
  collision_gap: 0.5
  connectivity_gap: 6.0
funnel:
  rho_inf: 1.9
  decay: 0.5
  m_lower: 1.5
  m_upper: 3.0
gains:
  kp: 0.1461889049524419
  kv: 1.0
limits:
  output: 2.0
guards:
  max_range: 8.0
  input_timeout: 0.3
simulation:
  duration: 45.0
  # the leader's state as the SITL platoons had it: the autopilot's 20 Hz stream over radios
  # without loss (the lossy radio is config/campaigns/rovers.yaml's, where this config is NO)
  v2v: {rate_hz: 20.0}
  leader:
    profile: csv
    path: ardupilot_rover_leader.csv
  initial:
    gaps: 2.3
    speeds: 0.0
  vehicle:
    dead_time: 0.12
    response: second
    natural_frequency: 1.425
    damping: 0.5173
    lead_time: 0.7865
    max_accel: 0.9975
    max_decel: 0.9971
    stop_at_zero: true
    stop_speed: 0.1
    coast_time: 2.0
    reverse: false
    max_speed: 2.5
  sensor:
    rate_hz: 20
    noise: 0.01
    max_range: 8.0
cooperative:
  leader_speed_weight: 1.0
  leader_accel_gain: 0.2
  fallback: range_rate
  fallback_filter: 0.2
