# BD at 100 Hz with |u| <= 30 kN, N = 150 (issue 9 item 4): the paper's bidirectional law
# (eq. v_d_bidirectional) with config/large_pf_100hz.yaml's gains, funnels and leader
# feed-forward, plus integral action on the velocity error (gains.ki, not in the paper; its
# force clamped to limits.integral). Why the integral: with a P-type velocity funnel every
# follower needs the same steady position correction against drag; BD's v_d telescopes, so
# those corrections pile up in the front follower's funnel term (N times one vehicle's) until
# it leaves its funnel (no BD variant held without it: docs/large-platoons.md). The integral
# takes the drag force over (clamp 25 kN: the drag at the leader's top speed is ~17 kN; a
# 10 kN clamp still lost N >= 25 at 56-59 s).
# V2V lost: the degraded mode (fallback hold) is PF, the gap ahead alone in the wide funnel with
# the held leader speed (the follower's term would telescope the leader's speed change into the
# front follower: with it the leader gap opened to 130 m at N = 150); when V2V returns, BD
# re-engages after recovery_time = 5 s (with 0 the take-back reached a 7.18 m gap, 0.62 m from
# Delta_con; with 5 s 5.08 m; its cost: the first 5 s, before any V2V message, run degraded as
# well, so the steady error is 0.049 m instead of 0.037 m). Gaps stay in the band: V2V lost at
# 30 s 3.41-5.08 m, lost and back at 60 s 3.89-5.08 m (seeds 1-10, N = 150).
# Evidence: `python benchmarks/large_platoon.py --config config/large_bd_100hz.yaml`,
# numbers in docs/large-platoons.md.
platoon: {vehicles: 150, architecture: bd, mode: dynamic, rate_hz: 100.0, desired_gap: 4.0,
  collision_gap: 0.2, connectivity_gap: 7.8}
funnel: {rho_inf: 0.1, decay: 0.1}
velocity_funnel: {a: 2.0, b: 0.0, c: 3.472985374694357, decay: 0.1}
gains: {kp: 0.0125, kv: 250000.0, ki: 80000.0}
limits: {output: 30000.0, integral: 25000.0}
cooperative:
  leader_speed_weight: 1.0
  leader_accel_gain: 1000.0
  timeout: 3.0
  extrapolate: true
  fallback: hold
  fallback_kp: 20.0
  recovery_time: 5.0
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
