# The paper's Section VI robot experiment (config/ir_robots.yaml) for the MAVLink HIL suite,
# with kp = 0.01 instead of the paper's 0.001: at 50 Hz with sensor noise kp = 0.001 is poor
# (see config/ir_robots.yaml); kp = 0.01 was measured to give far better funnel margins at the
# same peak speeds. Replace by the tuned robot config of the tuning issue once it exists.
platoon:
  vehicles: 4
  architecture: pf
  mode: kinematic
  rate_hz: 50
  desired_gap: 0.2         # Delta* [m]
  collision_gap: 0.05      # Delta_col [m]
  connectivity_gap: 0.65   # Delta_con [m], the sensors' range
funnel:                    # rho_p = 0.78 exp(-0.5 t) + 0.22
  rho_inf: 0.099
  decay: 0.5
  m_lower: 0.15
  m_upper: 0.45
gains:
  kp: 0.01
limits:
  output: 0.5              # |v| <= 0.5 m/s
guards:
  max_range: 0.65
  input_timeout: 0.2
simulation:
  duration: 18.0           # the paper's run
  seed: 3
  leader: {profile: constant, speed: 0.3}
  initial: {gaps: null, speeds: 0.0}
  vehicle: {motor_lag: 0.1, max_speed: 0.5}
  sensor:                  # infrared, 5-65 cm; DISTANCE_SENSOR adds 1 cm quantisation
    noise: 0.002
    dropout: 0.02
    min_range: 0.05
    max_range: 0.65
