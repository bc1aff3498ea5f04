# N = 150 followers at 100 Hz with |u| <= 30 kN: PPC-PF with the leader's speed and
# acceleration fed forward over V2V (PATH/Rajamani-style CACC term beside the paper's law, see
# ppc_embedded.controller.Cooperation), the Section V-A plant (leader, masses, disturbances).
# Design rules (numbers from benchmarks/large_platoon.py, docs/large-platoons.md):
#   * leader speed feed-forward in v_d (weight 1), leader acceleration on u (1000 kg, the mean
#     mass): each follower tracks the common leader reference, its gap loop only corrects its
#     own error, so errors do not add up along the string;
#   * velocity loop stiff: kv = 250000, c = 3.473 m/s, i.e. about 8.3e4 N per m/s near the
#     funnel centre (dt K / m = 1.7 < 2 for the lightest 500 kg vehicle at 100 Hz);
#   * position loop slow: kp = 0.0125, below the velocity loop (a faster one amplifies: kp
#     0.0175 gave amplification 1.053 at N = 10);
#   * rho_inf = 0.1 m, not the paper's 0.05 m: with 0.05 m the tail vehicle, whose leader
#     information is 1.6 s old with 100 ms V2V delay and 149 relay hops, works near its
#     funnel's edge, where the funnel gain outgrows the 100 Hz loop (seed 7: follower 150's
#     velocity funnel lost at 104.6 s); 0.1 m holds that case on all seeds;
#   * V2V older than 3 s (covers 100 ms delay + 149 relay hops of 10 ms + 20 % loss) is lost:
#     fallback "hold" keeps the last feed-forward, widens the funnel to (Delta_col, Delta_con)
#     with kp 20 and re-engages the funnels when V2V returns.
# Evidence: `python benchmarks/large_platoon.py` (batch simulator, 120 s, seeds 1-10), N = 150:
#   every funnel held on 10/10 seeds, margin 0.425, peak |u| 19.7 kN, amplification <= 1 on
#   9/10 seeds (worst 1.024, L2 1.000), worst steady error 0.165 m, gaps 3.939-4.165 m;
#   with V2V 100 ms delay, 20 % loss, 10 ms per relay hop: held on 10/10, margin 0.415,
#   peak |u| 19.8 kN, gaps 3.935-4.167 m; the other N and V2V cases: docs/large-platoons.md.
platoon: {vehicles: 150, architecture: pf, mode: dynamic, rate_hz: 100.0, desired_gap: 4.0,
  collision_gap: 0.2, connectivity_gap: 7.8}
funnel: {rho_inf: 0.1, decay: 0.1}
velocity_funnel: {a: 2.0, b: 0.0, c: 3.472985374694357, decay: 0.1}
gains: {kp: 0.0125, kv: 250000.0}
limits: {output: 30000.0}
cooperative:
  leader_speed_weight: 1.0
  leader_accel_gain: 1000.0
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
