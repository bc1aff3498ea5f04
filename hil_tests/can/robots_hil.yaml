# The paper's Section VI robot experiment (leader at 0.3 m/s, 4 followers, Delta* = 0.2 m, IR
# sensors 5-65 cm) for the CAN HIL tests, at 50 Hz with noisy, quantised, dropping sensors.
# kp = 0.02 instead of the paper's 0.001: measured on this plant (lock-step, seed 3), the paper's
# kp lets the funnel go (min margin -0.59) and kp = 0.01 too (-0.11, follower 4); 0.02 keeps
# every funnel (min margin 0.19). A tuned 50 Hz robot config is the subject of another issue.
platoon:
  vehicles: 4
  architecture: pf
  mode: kinematic
  rate_hz: 50
  desired_gap: 0.2
  collision_gap: 0.05
  connectivity_gap: 0.65
funnel:
  rho_inf: 0.099
  decay: 0.5
  m_lower: 0.15
  m_upper: 0.45
gains:
  kp: 0.02
limits:
  output: 0.5
guards:
  max_range: 0.65
  input_timeout: 0.2
simulation:
  duration: 18.0
  seed: 3
  leader: {profile: constant, speed: 0.3}
  initial: {gaps: [0.3, 0.25, 0.35, 0.3], speeds: 0.0}
  vehicle: {motor_lag: 0.1, max_speed: 0.5}
  sensor: {noise: 0.002, quantisation: 0.001, dropout: 0.02, min_range: 0.05, max_range: 0.65,
           rate_hz: 50}
