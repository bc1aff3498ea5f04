# N = 150 followers at 100 Hz with |u| <= 30 kN, RADAR ONLY (front gap + own speed, no V2V):
# the paper's PPC-PF law with a constant time-headway spacing inside its funnels
# (platoon.headway, docs/headway.md): e_i = gap_i - (d_0 + h v_i), h = 0.03 s, d_0 = 4 m.
# Design rules (benchmarks/headway_study.py, row a3):
#   * velocity stage of config/paper_pf_100hz.yaml unchanged (kv, c); rho_inf 0.849 m and the
#     position gain K_p = 4 kp / rho_inf^2 = 40.2 1/s at the funnel floor, as in that file;
#   * the headway makes the string stable: linearised, (1 + K_p h)^2 >= 2 K_p m / K_v is needed
#     (6.9 for the 1500 kg car at h = 0, so paper_pf_100hz.yaml collides from N = 25), while the
#     own speed now enters v_d with gain K_p h, so the sampled velocity loop's gain grows to
#     K_v (1 + K_p h): h = 0.02 loses N = 150, h = 0.03-0.05 holds, h >= 0.1 does not fit;
#   * guards.max_speed 30 m/s bounds the speed the spacing is computed from: the funnel edges
#     M = 3.8 - h * 30 = 2.9 m on both sides keep every gap in (Delta_col, Delta_con) for
#     |v| <= 30 m/s (the Section V-A leader tops at 25 m/s); the desired gap at 25 m/s is 4.75 m.
#   * not reached: rho_inf <= 0.2 m. A tight floor needs K_p >= v / rho_inf, which needs
#     h <~ 3 / K_p for the sampled velocity loop, and then (1 + K_p h)^2 >= 2 K_p m / K_v fails.
# Evidence: `python benchmarks/headway_study.py --seeds 1-10 --rows a3` (docs/headway.md):
#      N  held   coll   gaps m       amplif.  peak|u| N  worst |e| m (t >= 10 s)
#     10  10/10  0/10   3.98-5.19    1.000    18649      0.445
#     25  10/10  0/10   3.98-5.19    1.000    18749      0.445
#     50  10/10  0/10   3.97-5.20    1.000    18923      0.445
#    150  10/10  0/10   3.97-5.20    1.000    30000      0.445
#   (paper_pf_100hz.yaml, h = 0, same plant: collides on 10/10 seeds from N = 25)
# `ppc check config/headway_pf_100hz.yaml` (N = 150, seeds 1-3): OK, closest 48.6% of the width
#   from an edge, peak |u| 18.9 kN, saturated 0.00% of ticks.
platoon: {vehicles: 150, architecture: pf, mode: dynamic, rate_hz: 100.0, desired_gap: 4.0,
  collision_gap: 0.2, connectivity_gap: 7.8, headway: 0.03}
funnel: {rho_inf: 0.849, decay: 0.1}
velocity_funnel: {a: 2.0, b: 0.0, c: 3.472985374694357, decay: 0.1}
gains: {kp: 7.24405005, kv: 52648.93405349007}
limits: {output: 30000.0}
guards: {max_speed: 30.0}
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
