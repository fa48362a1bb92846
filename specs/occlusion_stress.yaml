# Occlusion stress test: 3 scenes x 3 difficulty bands x 2 test seeds (synth.seeds.TEST), 4 moving
# cameras, labels only (no video: identities from the 2D alone). Its numbers are test numbers;
# the validation twin is specs/occlusion_stress_validation.yaml.
#   python -m synth.dataset specs/occlusion_stress.yaml --out datasets/occlusion_stress --workers 2
#   python -m eval.run datasets/occlusion_stress --out eval_out/occlusion_stress
name: occlusion-stress
scenes: [boxing, dance, crossing]
seeds: [31000, 31001]
cams: 4
occlusion: [low, medium, hard]
engine: labels
frames: 150
fps: 25
resolution: 640x480
occlusion_tries: 12
