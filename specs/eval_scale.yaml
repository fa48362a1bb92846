# Scoring at dataset scale (benchmarks/eval_scale.py): 3 scenes x 17 seeds = 51 labels-only
# sequences, 4 moving cameras x 150 frames like the occlusion stress spec, no occlusion search.
# A speed benchmark: its seeds are test seeds (synth.seeds.TEST) and no setting is chosen on it.
#   python -m synth.dataset specs/eval_scale.yaml --out datasets/eval_scale --workers 2
#   python benchmarks/eval_scale.py extrapolate datasets/eval_scale --workers 2
name: eval-scale
scenes: [boxing, dance, crossing]
seeds: [33000, 33001, 33002, 33003, 33004, 33005, 33006, 33007, 33008, 33009, 33010, 33011, 33012, 33013, 33014, 33015, 33016]
cams: 4
engine: labels
frames: 150
fps: 25
resolution: 640x480
