# A wider scenario space around config/paper_pf_100hz.yaml: what each kind of draw looks like.
#   ppc campaign config/paper_pf_100hz.yaml --campaign config/campaigns/pf_100hz_space.yaml
runs: 200
seed: 7
parameters:
  simulation.duration: 60.0
  simulation.vehicle.mass: {choice: [[500, 1500], [800, 2000]]}
  simulation.vehicle.disturbance_amplitude: {choice: [[1000, 1500], [0, 500]]}
  simulation.initial.gaps: {uniform: [3.6, 4.4], per_vehicle: true}
  simulation.sensor.noise: {uniform: [0.0, 0.02]}
  simulation.sensor.quantisation: {choice: [0.0, 0.01]}
  simulation.sensor.dropout: {uniform: [0.0, 0.1]}
  simulation.sensor.rate_hz: {choice: [null, 50.0]}
  platoon.rate_hz: {choice: [100.0, 200.0]}
leaders:
  - {profile: paper}
  - {profile: constant, speed: 0.0}
  - {profile: random, max_speed: 25.0, max_accel: 1.5, max_jerk: 1.0}
faults:
  # a follower's front range sensor silent for up to 0.5 s (the input timeout is 0.1 s)
  - kind: sensor_dropout
    probability: 0.5
    vehicle: {choice: [1, 2, 5, 10]}
    sensor: front
    start: {uniform: [5.0, 55.0]}
    duration: {uniform: [0.05, 0.5]}
