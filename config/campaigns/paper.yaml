# The research configs (the paper's own gains and set-ups: paper_pf.yaml, paper_bd.yaml,
# ir_robots.yaml): their own leader, new vehicle draws. Not a certificate for a vehicle: the
# record says research and a node refuses it whatever the runs show; 20 runs say how the
# reproduction behaves beyond its seed.
runs: 20
seed: 3
