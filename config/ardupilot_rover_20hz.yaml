# ArduPilot Rover followers at 20 Hz (speed set-points over MAVLink, inputs at the autopilot's
# 20 Hz) behind a SITL rover leader, for ArduPilot Rover 4.7 SITL (issue 18; docs/rover-platoon.md).
# simulation.vehicle, measured on SITL (docs/vehicle-models.md):
#   second order with a zero, slewed at ~1 m/s^2, stopping at a zero set-point:
#     `ppc identify tests/data/ardupilot-rover-sitl-speed-steps.csv --max-speed 2.5`;
#   stop_speed 0.1 m/s / coast_time 2.0 s: ArduPilot's stop controller cuts the motor below
#     ATC_STOP_SPEED and the rover coasts (fitted to a SITL response recording, RMS 0.018 ->
#     0.010 m/s);
#   dead_time 0.12 s: the whole node path (rangefinder through the autopilot, the node's tick, the
#     set-point), fitted to follower 1 of a 2-follower SITL platoon run (RMS 0.019 m of gap);
#   reverse: false: RUN THE NODE WITH --no-reverse (it sends 0 below 0 and below the stop speed).
# simulation.leader: the leader is a rover too: ardupilot_rover_leader_command.csv (its
#   set-points: stand 10 s, 1 m/s, 0.5 m/s at 25 s, stop at 35 s) through this vehicle model
#   (benchmarks/sitl_leader_profile.py): it overshoots to 1.29 m/s, as on SITL.
# cooperative: the leader's speed over V2V, and its acceleration (0.2 s; was 0.5: on SITL with
#   4 followers the steady cruise error was 0.081-0.102 m with 0.5, 0.060-0.064 m with 0.2, the
#   model's 0.053-0.057 and 0.010-0.034 m; ppc check margins 40.0 -> 44.5 %).
# ppc tune now also requires the delay margin (+1 input period of dead time) and no string
#   amplification (ppc check): the 60-degree loop of the former config amplified at every funnel
#   up to 2.9 m; with the margin 0.4 the narrowest passing funnel is 0.354 x (0.26 1/s at e = 0)
#   with rho_inf 1.02 m: the steady funnel 2.3 -0.51/+1.02 m. Margin 0.4, not 0.2: on SITL the
#   first dip of follower 1 went 3-4 cm deeper than this model says; the 0.2-margin design
#   (rho_inf 0.84 m) held 4 followers in one SITL run and lost followers 3 and 4 in another.
# Made by: ppc tune config/ardupilot_rover_20hz.yaml --rate 20 --v-max 2 --noise 0.01 --margin 0.4
# Tuned by `ppc tune` for 20 Hz from config/ardupilot_rover_20hz.yaml.
# Design rules: kp = 0.0297495, position loop 0.2595 1/s (0.354 x the fastest the rules allow)
# Evidence (simulated at 20 Hz, required margin 0.4):
#   seed 1: funnels held, closest 40.0% of the width from an edge, peak |output| 1.518 m/s (at the limit on 0.00% of ticks), gaps 1.995..2.648 m
#   seed 2: funnels held, closest 40.0% of the width from an edge, peak |output| 1.52 m/s (at the limit on 0.00% of ticks), gaps 1.995..2.648 m
#   seed 3: funnels held, closest 40.2% of the width from an edge, peak |output| 1.523 m/s (at the limit on 0.00% of ticks), gaps 1.995..2.648 m
platoon:
  vehicles: 4
  architecture: pf
  mode: kinematic
  rate_hz: 20.0
  desired_gap: 2.3
  collision_gap: 0.5
  connectivity_gap: 6.0
funnel:
  rho_inf: 1.0158535452173953
  decay: 0.5
  m_lower: 1.5
  m_upper: 3.0
gains:
  kp: 0.02974947211456325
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
  fallback: hold
  fallback_kp: 0.8
