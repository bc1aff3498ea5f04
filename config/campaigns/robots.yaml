# The campaign of the small kinematic config ir_robots_50hz.yaml:
# their own leader and sensors, the vehicles' draws anew every run, and where a config feeds
# the leader's speed forward (cooperative:), V2V as on the road (10 Hz beacons, 100-300 ms,
# 20 % Gilbert-Elliott loss in bursts of 3). 300 runs: a bound of 0.0099 without a violation.
runs: 300
seed: 4
target: 0.01
parameters:
  simulation.v2v.rate_hz: 10.0
  simulation.v2v.delay: {uniform: [0.1, 0.3]}
  simulation.v2v.loss: 0.2
  simulation.v2v.burst: 3.0
