# ArduPilot Rover followers at 20 Hz (speed set-points over MAVLink; inputs at the
# autopilot's 20 Hz: simulation.sensor.rate_hz 20) behind a leader accelerating to 1 m/s
# (ardupilot_rover_leader.csv: 0 until 2 s, then 1 m/s^2 to 1 m/s), 1 cm range noise.
# simulation.vehicle: `ppc identify tests/data/ardupilot-rover-sitl-speed-steps.csv
#   --max-speed 2.5` (second order with a zero, set-point slewed at ~1 m/s^2, stops at a
#   zero set-point; RMS speed error 0.0125 m/s on the ArduPilot Rover SITL trace).
# Without feed-forward the funnel term must produce the leader's 1 m/s itself and `ppc
#   tune` is infeasible on this vehicle (phase margin 42 deg < 45 at the widest funnel of
#   this geometry). cooperative.leader_speed (V2V) carries the leader's speed; the
#   predecessor's speed instead was measured string-unstable (funnel lost at 4-7 s with 4
#   followers: each rover's 30% overshoot adds up). fallback_kp: the same 0.8 1/s loop on
#   the wide fallback funnel (the default 20 destabilises this vehicle at start-up).
# Made by: ppc tune config/ardupilot_rover_20hz.yaml --rate 20 --v-max 2 --noise 0.01 --margin 0.2
# Position loop: phase margin 60 deg (ppc check's estimate).
# ppc check evidence (60 s, 3 seeds, required margin 0.2; N via config.replace(vehicles=N)):
#   N = 1: OK, funnels held, closest 28.1% of the width from an edge, gaps 2.250..2.717 m, peak 1.05 m/s
#   N = 2: OK, funnels held, closest 28.1% of the width from an edge, gaps 2.250..2.717 m, peak 1.05 m/s
#   N = 4: OK, funnels held, closest 28.0% of the width from an edge, gaps 2.250..2.717 m, peak 1.05 m/s
# Tuned by `ppc tune` for 20 Hz from config/ardupilot_rover_20hz.yaml.
# Design rules: kp = 0.000738144, position loop 0.803 1/s
# Evidence (simulated at 20 Hz, required margin 0.2):
#   seed 1: funnels held, closest 28.3% of the width from an edge, peak |output| 1.054 m/s (at the limit on 0.00% of ticks), gaps 2.263..2.716 m
#   seed 2: funnels held, closest 28.0% of the width from an edge, peak |output| 1.054 m/s (at the limit on 0.00% of ticks), gaps 2.264..2.717 m
#   seed 3: funnels held, closest 31.2% of the width from an edge, peak |output| 1.054 m/s (at the limit on 0.00% of ticks), gaps 2.25..2.699 m
platoon:
  vehicles: 4
  architecture: pf
  mode: kinematic
  rate_hz: 20.0
  desired_gap: 2.3
  collision_gap: 0.5
  connectivity_gap: 6.0
funnel:
  rho_inf: 0.09095622849895382
  decay: 0.5
  m_lower: 1.5
  m_upper: 3.0
gains:
  kp: 0.0007381437002354028
  kv: 1.0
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
    max_range: 8.0
cooperative:
  leader_speed: 1.0
  fallback: hold
  fallback_kp: 0.8
