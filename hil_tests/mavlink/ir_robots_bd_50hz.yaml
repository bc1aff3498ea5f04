# HIL test config (BD over MAVLink), made by:
#   ppc tune IR_ROBOTS_BD --rate 50 --v-max 0.5 --noise 0.01 --margin 0.2 --seeds 2 --jobs 1
# where IR_ROBOTS_BD is config/ir_robots.yaml with platoon.architecture: bd.
# Tuned by `ppc tune` for 50 Hz from config/ir_robots.yaml with architecture bd.
# Design rules: kp = 0.0361855, position loop 86.18 1/s
# Evidence (simulated at 50 Hz, required margin 0.2):
#   seed 1: funnels held, closest 24.7% of the width from an edge, peak |output| 0.5 m/s (at the limit on 34.52% of ticks), gaps 0.194..0.3836 m
#   seed 2: funnels held, closest 24.0% of the width from an edge, peak |output| 0.5 m/s (at the limit on 36.96% of ticks), gaps 0.1996..0.3805 m
platoon:
  vehicles: 4
  architecture: bd
  mode: kinematic
  rate_hz: 50.0
  desired_gap: 0.2
  collision_gap: 0.05
  connectivity_gap: 0.65
funnel:
  rho_inf: 0.15530220069528558
  decay: 0.5
  m_lower: 0.15
  m_upper: 0.45
gains:
  kp: 0.036185506014738356
  kv: 1.0
limits:
  output: 0.5
guards:
  max_range: 0.65
  input_timeout: 0.2
simulation:
  duration: 18.0
  leader:
    profile: constant
    speed: 0.3
  initial:
    gaps: 0.2
    speeds: 0.0
  vehicle:
    motor_lag: 0.1
    max_speed: 0.5
  sensor:
    min_range: 0.05
    max_range: 0.65
    rate_hz: 50
    noise: 0.01
