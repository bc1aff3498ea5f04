# Which campaigns certify which shipped config (`ppc campaign --certify [NAME ...]` runs them
# and rewrites NAME.verdict.json: OK only when every campaign of the config is OK).
# purpose: vehicle (a node may run it when certified) or research (the paper's reproductions:
# recorded, never run by a node).
large_pf_relay_100hz.yaml: {purpose: vehicle, campaigns: [road_n150.yaml, road_n25.yaml]}
large_pf_100hz.yaml: {purpose: vehicle, campaigns: [road_n150.yaml, road_n25.yaml]}
large_bd_100hz.yaml: {purpose: vehicle, campaigns: [road_n150.yaml, road_n25.yaml]}
headway_pf_100hz.yaml: {purpose: vehicle, campaigns: [road_n150.yaml, road_n25.yaml]}
road_bd_100hz.yaml: {purpose: vehicle, campaigns: [road_n150.yaml, road_n25.yaml]}
paper_pf_100hz.yaml: {purpose: vehicle, campaigns: [pf_100hz_evidence.yaml]}
ir_robots_50hz.yaml: {purpose: vehicle, campaigns: [robots.yaml]}
ardupilot_rover_20hz.yaml: {purpose: vehicle, campaigns: [rovers.yaml]}
ardupilot_rover_50hz.yaml: {purpose: vehicle, campaigns: [rovers.yaml]}
paper_pf.yaml: {purpose: research, campaigns: [paper.yaml]}
paper_bd.yaml: {purpose: research, campaigns: [paper.yaml]}
ir_robots.yaml: {purpose: research, campaigns: [paper.yaml]}
