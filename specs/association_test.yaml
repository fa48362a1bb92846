# Association test set: 3 scenes x 10 test seeds (synth.seeds.TEST), 4 moving cameras x 250
# frames, labels only (no video: no appearance cue). The association numbers in the docs
# come from here; nothing was tuned on it (validation twin: specs/association_validation.yaml).
#   python -m synth.dataset specs/association_test.yaml --out datasets/association_test --workers 2
#   python benchmarks/association.py datasets/association_test
name: association-test
scenes: [boxing, dance, crossing]
seeds: {start: 32000, count: 10}
cams: 4
engine: labels
frames: 250
fps: 25
resolution: 640x480
