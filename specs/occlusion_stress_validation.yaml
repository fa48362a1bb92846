# Occlusion stress validation: 3 scenes x 3 bands x 2 validation seeds (synth.seeds.VALIDATION), 4 moving
# cameras, labels only (no video: identities from the 2D alone). Settings are chosen
# here, never reported (the test twin is specs/occlusion_stress.yaml).
#   python -m synth.dataset specs/occlusion_stress_validation.yaml --out datasets/occlusion_stress_validation --workers 2
#   python -m eval.run datasets/occlusion_stress_validation --out eval_out/occlusion_stress_validation
name: occlusion-stress-validation
scenes: [boxing, dance, crossing]
seeds: [24100, 24101]
cams: 4
occlusion: [low, medium, hard]
engine: labels
frames: 150
fps: 25
resolution: 640x480
occlusion_tries: 12
