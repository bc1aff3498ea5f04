# N = 150 followers at 100 Hz with |u| <= 30 kN: config/large_pf_100hz.yaml (leader speed and
# acceleration fed forward over V2V beside the paper's PF law) plus two additions (neither in the
# paper; see ppc_embedded.controller.Cooperation and VehicleController):
#   * the relayed distance error to the leader (cooperative.leader_distance_weight: 1): every follower
#     broadcasts e_i + E_{i-1}, its follower adds the received value (brought to now with its own
#     odometry) to its gap error inside the funnel, so follower i regulates its distance error to
#     the leader and the gap errors no longer add up along the string (E_ss of eq. metric2
#     invariant to N: 0.40 at N = 10..150 with this alone);
#   * integral action on the velocity error (gains.ki, force clamped to limits.integral = 25 kN,
#     above the ~17 kN drag at the leader's top speed): the drag bias every follower's P-type
#     velocity funnel left (0.15 m steady gap error) is taken over (E_ss 0.02, worst steady gap
#     error 0.025 m).
# Needs the predecessor's V2V message (its distance error) besides the leader's state; without it
# (older than timeout) the vehicle falls back as large_pf_100hz.yaml does.
# Gains, funnels and plant otherwise unchanged from large_pf_100hz.yaml (its design rules hold).
# Evidence: `python benchmarks/large_platoon.py --config config/large_pf_relay_100hz.yaml`,
# numbers in docs/large-platoons.md.
platoon: {vehicles: 150, architecture: pf, mode: dynamic, rate_hz: 100.0, desired_gap: 4.0,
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
  leader_distance_weight: 1.0
  max_distance_error: 1.0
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
