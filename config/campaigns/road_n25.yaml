# road_n150.yaml's scenario space at N = 25 (issue 20): 1,000 runs without a violation bound
# the violation probability by 0.0030 (one-sided Clopper-Pearson 95 %), the 0.3 % target.
# The configs are designed for N = 150; this campaign certifies them for the shorter string too
# (platoon.vehicles is the one non-simulation key a certifying campaign may set).
#   ppc campaign config/large_pf_relay_100hz.yaml --campaign config/campaigns/road_n25.yaml
runs: 1000
seed: 25
target: 0.003
parameters:
  platoon.vehicles: 25
  simulation.duration: 80.0
  simulation.v2v.rate_hz: 10.0
  simulation.v2v.delay: {uniform: [0.1, 0.3]}
  simulation.v2v.loss: 0.2
  simulation.v2v.burst: 3.0
leaders:
  - {profile: emergency_stop}
  - {profile: hard_brake, to_speed: {uniform: [0.0, 15.0]}}
  - {profile: accelerate, accel: {uniform: [1.0, 2.0]}}
  - {profile: traffic_wave, frequency: {uniform: [0.05, 0.3]}, amplitude: {uniform: [1.0, 3.0]}}
  - {profile: stop_and_go}
  - {profile: paper}
