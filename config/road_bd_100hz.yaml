# BD at 100 Hz, N = 150 and N = 25, for V2V as it is on the road (issue 20): config/large_bd_100hz.yaml
# (the paper's BD law, eq. v_d_bidirectional, with leader feed-forward and integral action; its
# comments explain those) with three changes for 10 Hz beacons, 100-300 ms latency, 20 % bursty loss:
#   * funnel.rho_inf 0.1 -> 0.8: the steady funnel is 8x wider (+-0.8 m of error at steady
#     state), so the followers that hear of an emergency stop late (a burst of lost beacons) stay
#     inside it; the funnel is a safety envelope here more than a performance bound. Narrower
#     ones failed a campaign: 0.45 lost vehicle 1's funnel in run 226 of 226 at N = 25 (an
#     emergency stop at 282 ms: near the edge PPC's rising gain made v_d swing and the force
#     bang-bang); 0.6 was certified (300 of 300, 1000 of 1000) but lost 1 of 300 runs of an
#     independent N = 25 seed (an emergency stop after a V2V outage, error -0.67 m);
#   * gains.kp 0.0125 -> 0.8 = 0.0125 x (0.8 / 0.1)^2: the position loop's linear gain
#     (about 4 kp / rho_inf^2) kept, so widening the funnel does not slow the loop;
#   * cooperative.blend_time 0.5: a beacon's step of v_ff fades in (first order, 0.5 s).
# Certified by its campaigns (config/campaigns/certify.yaml: road_n150.yaml, road_n25.yaml):
#   ppc campaign --certify road_bd_100hz
# the record beside this file says what they found; docs/v2v.md, "A design for the road".
platoon: {vehicles: 150, architecture: bd, mode: dynamic, rate_hz: 100.0, desired_gap: 4.0,
  collision_gap: 0.2, connectivity_gap: 7.8}
funnel: {rho_inf: 0.8, decay: 0.1}
velocity_funnel: {a: 2.0, b: 0.0, c: 3.472985374694357, decay: 0.1}
gains: {kp: 0.8, kv: 250000.0, ki: 80000.0}
limits: {output: 30000.0, integral: 25000.0}
cooperative:
  leader_speed_weight: 1.0
  leader_accel_gain: 1000.0
  timeout: 3.0
  extrapolate: true
  fallback: hold
  fallback_kp: 20.0
  recovery_time: 5.0
  blend_time: 0.5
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
