# N = 150 followers at 100 Hz with |u| <= 30 kN: PPC-PF with the leader's speed and
# acceleration fed forward over V2V (PATH/Rajamani-style CACC term beside the paper's law, see
# ppc_embedded.controller.Cooperation), the Section V-A plant (leader, masses, disturbances).
# Design rules (core helper's design study, numbers from benchmarks/large_platoon.py):
#   * leader speed feed-forward in v_d (weight 1), leader acceleration on u (1000 kg, the mean
#     mass): each follower tracks the common leader reference, its gap loop only corrects its
#     own error, so errors do not add up along the string;
#   * velocity loop stiff: kv = 250000, c = 3.473 m/s, i.e. about 8.3e4 N per m/s near the
#     funnel centre (dt K / m = 1.7 < 2 for the lightest 500 kg vehicle at 100 Hz);
#   * position loop slow at the floor: kp = 0.0125 with rho_inf = 0.05 m (the paper's),
#     about 20 1/s near the funnel centre at the floor, below the velocity loop;
#   * V2V older than 3 s (covers 100 ms delay + 149 relay hops of 10 ms + 20 % loss) is lost:
#     fallback "hold" keeps the last feed-forward, widens the funnel to (Delta_col, Delta_con)
#     with kp 20 and re-engages the funnels when V2V returns.
# Evidence: `python benchmarks/large_platoon.py --seeds 1-10` (batch simulator, 120 s, seeds 1-10):
#      N  held   margin  peak|u| N  amplif.  worst |e| m (t >= 10 s)  vs N=10  E_ss    gaps m
#     10  10/10  0.495   18814      1.026    0.1469                   1.000    3.58    3.943-4.147
#     25  10/10  0.450   18954      1.028    0.1471                   1.001    11.90   3.941-4.147
#     50  10/10  0.449   18967      1.027    0.1471                   1.001    29.44   3.943-4.147
#    100  10/10  0.441   21652      1.025    0.1470                   1.000    73.40   3.944-4.147
#    150  10/10  0.443   23808      1.034    0.1463                   0.996    126.15  3.941-4.146
#   N = 150 with V2V 100 ms delay, 20 % loss, 10 ms per relay hop: funnels held on 9/10 seeds
#     (seed 7: follower 150's velocity funnel at 104.6 s, u at the 30 kN limit on 0.14 % of
#     ticks), gaps 3.937-4.149 m on all 10;
#   V2V lost at 30 s (degraded mode, nominal funnel left on purpose): gaps 3.424-5.107 m,
#     inside (Delta_col, Delta_con) = (0.2, 7.8) m on all 10 seeds;
#   lost at 30 s and back at 60 s: gaps 3.908-5.383 m on all 10 seeds.
platoon: {vehicles: 150, architecture: pf, mode: dynamic, rate_hz: 100.0, desired_gap: 4.0,
  collision_gap: 0.2, connectivity_gap: 7.8}
funnel: {rho_inf: 0.05, decay: 0.1}
velocity_funnel: {a: 2.0, b: 0.0, c: 3.472985374694357, decay: 0.1}
gains: {kp: 0.0125, kv: 250000.0}
limits: {output: 30000.0}
cooperative:
  leader_speed: 1.0
  leader_accel: 1000.0
  timeout: 3.0
  extrapolate: true
  fallback: hold
  fallback_kp: 20.0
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
