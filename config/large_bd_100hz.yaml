# BD at 100 Hz with |u| <= 30 kN, N = 150 (issue 9 item 4): the paper's bidirectional law
# (eq. v_d_bidirectional) with config/large_pf_100hz.yaml's gains, funnels and leader
# feed-forward, plus integral action on the velocity error (gains.ki, not in the paper; its
# force clamped to limits.integral). Why the integral: with a P-type velocity funnel every
# follower needs the same steady position correction against drag; BD's v_d telescopes, so
# those corrections pile up in the front follower's funnel term (N times one vehicle's) until
# it leaves its funnel (no BD variant held without it: docs/large-platoons.md). The integral
# takes the drag force over (clamp 25 kN: the drag at the leader's top speed is ~17 kN; a
# 10 kN clamp still lost N >= 25 at 56-59 s).
# WARNING: it needs V2V. With V2V lost the held leader speed must be corrected by the position
# terms, and BD telescopes them again: the leader gap opens to 130 m (connectivity lost) on
# every seed at N = 150; the fallbacks hold (kp 0.5-1000) and range_rate fail too. Use it only
# where V2V is reliable, or use a PF config.
# Evidence: `python benchmarks/large_platoon.py --config config/large_bd_100hz.yaml`,
# numbers in docs/large-platoons.md.
platoon: {vehicles: 150, architecture: bd, mode: dynamic, rate_hz: 100.0, desired_gap: 4.0,
  collision_gap: 0.2, connectivity_gap: 7.8}
funnel: {rho_inf: 0.1, decay: 0.1}
velocity_funnel: {a: 2.0, b: 0.0, c: 3.472985374694357, decay: 0.1}
gains: {kp: 0.0125, kv: 250000.0, ki: 80000.0}
limits: {output: 30000.0, integral: 25000.0}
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
