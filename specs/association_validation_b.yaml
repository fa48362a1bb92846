# The second association validation set: 3 scenes x 10 more validation seeds (24010-24019,
# synth.seeds.VALIDATION), otherwise as specs/association_validation.yaml (4 moving cameras x
# 250 frames, labels only). Added 2026-12-21 when a choice made on the first set (8 -> 4
# wrong there) did not hold on the test twin: a setting is chosen on both sets together.
#   python -m synth.dataset specs/association_validation_b.yaml --out datasets/association_validation_b --workers 2
#   python benchmarks/association.py datasets/association_validation_b
name: association-validation-b
scenes: [boxing, dance, crossing]
seeds: {start: 24010, count: 10}
cams: 4
engine: labels
frames: 250
fps: 25
resolution: 640x480
