# The campaign of the ArduPilot rover configs (ardupilot_rover_*.yaml): their own rover leader
# and sensors, the vehicles' draws anew every run, and V2V as a rover platoon has it: the
# leader's state over telemetry radios at the autopilot's 20 Hz stream rate, 20-100 ms one way,
# 20 % Gilbert-Elliott loss in bursts of 3 (harsher than the SITL runs of docs/rover-platoon.md,
# whose radio mesh had no latency or loss of its own). Not road V2V (robots.yaml, road_n*.yaml):
# on 10 Hz road beacons with 100-300 ms the rover configs are NO (docs/rover-platoon.md).
# 300 runs: a bound of 0.0099 without a violation.
runs: 300
seed: 5
target: 0.01
parameters:
  simulation.v2v.rate_hz: 20.0
  simulation.v2v.delay: {uniform: [0.02, 0.1]}
  simulation.v2v.loss: 0.2
  simulation.v2v.burst: 3.0
