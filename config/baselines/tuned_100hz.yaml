# Written by `python benchmarks/tune_baselines.py --write config/baselines/tuned_100hz.yaml` (2026-12-16 09:53 UTC): rate 100 Hz, |u| <= 30000 N, model error 15 %, N = [10, 25], seeds [1, 2, 3], T = 120 s.
acc: {headway: 0.3, lam: 64}
cacc: {c1: 0.75, xi: 2, omega_n: 32}
ploeg: {headway: 0.3, kp: 1024, kd: 11.2}
linear-pf: {kp: 1024, kv: 128}
linear-bd: {kp: 1024, kv: 32}
