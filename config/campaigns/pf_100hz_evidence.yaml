# The 1,000-run evidence campaign of config/paper_pf_100hz.yaml (N = 10, 100 Hz): random smooth
# leader profiles, 1 cm range-sensor noise, 5% dropped samples, new vehicle draws every run.
#   ppc campaign config/paper_pf_100hz.yaml --campaign config/campaigns/pf_100hz_evidence.yaml
runs: 1000
seed: 1
parameters:
  simulation.sensor.noise: 0.01
  simulation.sensor.dropout: 0.05
leaders:
  # the paper's leader peaks at 25 m/s, 1.875 m/s^2, 0.06 m/s^3 (jerk at t = 0)
  - {profile: random, max_speed: 25.0, max_accel: 1.5, max_jerk: 1.0}
