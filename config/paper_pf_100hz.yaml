# Tuned by `ppc tune` for 100 Hz from config/paper_pf.yaml.
# Design rules: kp = 7.24683, position loop 110.7 1/s; kv = 52648.9, c = 3.47299 m/s, velocity loop 50 1/s
# Evidence (simulated at 100 Hz, required margin 0.05):
#   seed 1: funnels held, closest 47.2% of the width from an edge, peak |output| 3e+04 N (at the limit on 0.27% of ticks), gaps 3.979..4.452 m
#   seed 2: funnels held, closest 47.7% of the width from an edge, peak |output| 3e+04 N (at the limit on 0.12% of ticks), gaps 3.977..4.452 m
#   seed 3: funnels held, closest 48.3% of the width from an edge, peak |output| 3e+04 N (at the limit on 0.08% of ticks), gaps 3.978..4.452 m
platoon: {vehicles: 10, architecture: pf, mode: dynamic, rate_hz: 100.0, desired_gap: 4.0,
  collision_gap: 0.2, connectivity_gap: 7.8}
funnel: {rho_inf: 0.84922148701323, decay: 0.1}
velocity_funnel: {a: 2.0, b: 0.0, c: 3.472985374694357, decay: 0.1}
gains: {kp: 7.246825402254518, kv: 52648.93405349007}
limits: {output: 30000.0}
simulation:
  duration: 120.0
  seed: 1
  leader: {profile: paper}
  initial: {gaps: 4.0, speeds: 0.0}
  vehicle:
    mass: [500, 1500]
    drag_linear: 50.0
    drag_quadratic: 25.0
    disturbance_amplitude: [1000, 1500]
    disturbance_frequency: [6.2832, 12.5664]
    disturbance_phase: [0.0, 6.2832]
