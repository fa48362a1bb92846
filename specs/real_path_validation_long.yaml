# Real-detector long validation sequences: two dances at validation seeds (synth.seeds.VALIDATION),
# 4 moving cameras, 250 frames like the long test sequences, Workbench 640x480, realistic bodies
# (~13 min per sequence on 2 cores). The calibration and tracking-validation sets hold 100-frame
# dances and 250-frame boxing only; the dance test sequence's failure (a crop locked onto the other
# dancer, re-identified as the person it left) needs long dances to be checked on validation.
# Never report numbers from it.
#   python -m synth.dataset specs/real_path_validation_long.yaml --out datasets/real_path_validation_long --workers 1
#   python benchmarks/tracking.py datasets/real_path_validation_long
name: real-path-validation-long
scenes: [dance]
seeds: {start: 23000, count: 2}
cams: 4
engine: workbench
frames: 250
fps: 25
resolution: 640x480
