# Association validation set: 3 scenes x 10 validation seeds (synth.seeds.VALIDATION),
# 4 moving cameras x 250 frames, labels only (no video: no appearance cue). The camera-free
# association's cues and margins and the calibrated association are chosen here; never
# report numbers from it (the test twin is specs/association_test.yaml).
#   python -m synth.dataset specs/association_validation.yaml --out datasets/association_validation --workers 2
#   python benchmarks/association.py datasets/association_validation
name: association-validation
scenes: [boxing, dance, crossing]
seeds: {start: 24000, count: 10}
cams: 4
engine: labels
frames: 250
fps: 25
resolution: 640x480
