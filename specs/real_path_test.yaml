# Real-detector test set: 3 scenes x 3 test seeds (synth.seeds.TEST), 4 moving cameras,
# Workbench 640x480, realistic bodies, 60 frames (~1.5 min per sequence on 2 cores).
# The README's and the model card's real-path numbers come from here (and from the
# 250-frame demo and dance/crossing seed 30000); nothing was tuned on it.
#   python -m synth.dataset specs/real_path_test.yaml --out datasets/real_path_test --workers 1
#   python benchmarks/real_path.py datasets/real_path_test
name: real-path-test
scenes: [boxing, dance, crossing]
seeds: {start: 30000, count: 3}
cams: 4
engine: workbench
frames: 60
fps: 25
resolution: 640x480
