# The paper's Section VI experiment: a leader and 4 follower robots with infrared range sensors
# (5-65 cm), controlled at the kinematic level (the output is the velocity set-point v_d).
# kp = 0.001 is the paper's value; it is unstable when sampled at 20 Hz and loses the funnel with
# >= 2 mm of sensor noise (measured), see README "Putting the paper's gains on a vehicle".
platoon:
  vehicles: 4
  architecture: pf
  mode: kinematic
  rate_hz: 50
  desired_gap: 0.2         # Delta* [m]
  collision_gap: 0.05      # Delta_col [m]
  connectivity_gap: 0.65   # Delta_con [m], the sensors' range
funnel:                    # rho_p = 0.78 exp(-0.5 t) + 0.22 = eq. (performance_functions)
  rho_inf: 0.099           # 0.22 * max(M) [m]
  decay: 0.5
  m_lower: 0.15
  m_upper: 0.45
gains:
  kp: 0.001
limits:
  output: 0.5              # |v| <= 0.5 m/s, what the motor controllers implement
guards:
  max_range: 0.65          # the infrared sensors read 5-65 cm
  input_timeout: 0.2
simulation:
  duration: 18.0           # the experiment lasted about 18 s
  leader: {profile: constant, speed: 0.3}   # p_0(t) = 0.3 t
  initial: {gaps: 0.2, speeds: 0.0}
  vehicle: {motor_lag: 0.1, max_speed: 0.5} # embedded motor controllers: first-order, |v| <= 0.5
  sensor:                  # infrared proximity sensors
    min_range: 0.05
    max_range: 0.65
    rate_hz: 50
