# Real-detector long test sequences: dance and crossing at test seed 30000 (synth.seeds.TEST),
# 4 moving cameras, 250 frames like the README demo (boxing_s0), Workbench 640x480,
# realistic bodies (~18 min per sequence on 2 cores). Issue 13's goals are stated on these
# and the demo; nothing was tuned on them.
#   python -m synth.dataset specs/real_path_test_long.yaml --out datasets/real_path_test_long --workers 1
#   python benchmarks/real_path.py datasets/real_path_test_long
name: real-path-test-long
scenes: [dance, crossing]
seeds: [30000]
cams: 4
engine: workbench
frames: 250
fps: 25
resolution: 640x480
