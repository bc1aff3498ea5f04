# Tuned by `ppc tune` for 50 Hz from config/ir_robots.yaml.
# Design rules: kp = 0.00974504, position loop 5 1/s
# Evidence (simulated at 50 Hz, required margin 0.2):
#   seed 1: funnels held, closest 22.1% of the width from an edge, peak |output| 0.5 m/s (at the limit on 3.55% of ticks), gaps 0.1996..0.4353 m
#   seed 2: funnels held, closest 21.8% of the width from an edge, peak |output| 0.5 m/s (at the limit on 3.00% of ticks), gaps 0.1996..0.4323 m
#   seed 3: funnels held, closest 20.9% of the width from an edge, peak |output| 0.5 m/s (at the limit on 4.00% of ticks), gaps 0.1999..0.4345 m
platoon:
  vehicles: 4
  architecture: pf
  mode: kinematic
  rate_hz: 50.0
  desired_gap: 0.2
  collision_gap: 0.05
  connectivity_gap: 0.65
funnel:
  rho_inf: 0.16729630753085295
  decay: 0.5
  m_lower: 0.15
  m_upper: 0.45
gains:
  kp: 0.009745035027351301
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
