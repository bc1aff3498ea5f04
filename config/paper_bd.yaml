# The paper's Section V-A set-up, bidirectional (BD) architecture.
# Gains are the paper's continuous-time ones: they need a fast loop (about 1 kHz, measured);
# see README "Putting the paper's gains on a vehicle" before copying them to a vehicle.
platoon:
  vehicles: 10
  architecture: bd
  mode: dynamic          # the controller outputs the force u [N], eq. (u)
  rate_hz: 1000
  desired_gap: 4.0       # Delta* [m]
  collision_gap: 0.2     # Delta_col = 0.05 Delta* [m]
  connectivity_gap: 7.8  # Delta_con = 1.95 Delta* [m]
funnel:                  # eq. (performance_functions); M from eq. (M_upper+lower) = 0.95 Delta*
  rho_inf: 0.05          # steady-state error bound [m]
  decay: 0.1             # l [1/s]
velocity_funnel:         # rho_v = (a |e_v(0)| + b) exp(-decay t) + c
  a: 2.0
  b: 0.0
  c: 0.1
  decay: 0.1
gains:
  kp: 10.0
  kv: 1000.0
limits:
  output: null           # the paper imposes no input limit (it states |u| <= 30 kN as a result)
simulation:                # Section V-A
  duration: 120.0
  seed: 1                  # masses, disturbances: drawn from the ranges below
  leader: {profile: paper} # the piecewise v_0(t)
  initial: {gaps: 4.0, speeds: 0.0}
  vehicle:
    mass: [500, 1500]                      # kg
    drag_linear: 50.0                      # f(v) = -50 v - 25 |v| v
    drag_quadratic: 25.0
    disturbance_amplitude: [1000, 1500]    # N
    disturbance_frequency: [6.2832, 12.5664]  # [2 pi, 4 pi] rad/s
    disturbance_phase: [0.0, 6.2832]
