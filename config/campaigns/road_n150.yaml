# The road campaign of the N = 150 configs (large_*_100hz.yaml, headway_pf_100hz.yaml; issue
# 20): 100 Hz control, 30 kN, the Section V-A vehicles drawn anew every run, V2V as on the road
# (10 Hz beacons with their own phases, 100-300 ms latency, 20 % Gilbert-Elliott loss in bursts
# of 3 messages on average) and the leader profiles of real traffic (ppc_embedded.sim.leaders).
# 300 runs without a violation bound the violation probability by 0.0099 (one-sided
# Clopper-Pearson 95 %), under the 1 % target. Every run must hold every funnel and keep every
# gap in (Delta_col, Delta_con): the emergency stop is one of the leaders.
#   ppc campaign config/large_pf_relay_100hz.yaml --campaign config/campaigns/road_n150.yaml
# (`ppc campaign --certify` runs it for the configs config/campaigns/certify.yaml names)
runs: 300
seed: 20
target: 0.01
parameters:
  simulation.duration: 80.0
  simulation.v2v.rate_hz: 10.0
  simulation.v2v.delay: {uniform: [0.1, 0.3]}
  simulation.v2v.loss: 0.2
  simulation.v2v.burst: 3.0
leaders:
  - {profile: emergency_stop}                                 # 6 m/s^2 from 25 m/s to standstill
  - {profile: hard_brake, to_speed: {uniform: [0.0, 15.0]}}   # 3 m/s^2 from 25 m/s
  - {profile: accelerate, accel: {uniform: [1.0, 2.0]}}       # 5 -> 25 m/s at up to 2 m/s^2
  - {profile: traffic_wave, frequency: {uniform: [0.05, 0.3]}, amplitude: {uniform: [1.0, 3.0]}}
  - {profile: stop_and_go}                                    # 15 m/s <-> standstill, 2 m/s^2
  - {profile: paper}                                          # the design case
