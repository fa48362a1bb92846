# Rendered occlusion stress test: 3 scenes x 3 difficulty bands x 1 seed, 4 moving cameras,
# Workbench at 640x480 (~0.5 s per view-frame: ~7 min per sequence on 2 cores).
#   python -m synth.dataset specs/occlusion_stress_rendered.yaml --out datasets/occlusion_stress_rendered --workers 2
#   python -m eval.run datasets/occlusion_stress_rendered --detector sim,mediapipe --out eval_out/occ_rendered
name: occlusion-stress-rendered
scenes: [boxing, dance, crossing]
seeds: [0]
cams: 4
occlusion: [low, medium, hard]
engine: workbench
frames: 200
fps: 25
resolution: 640x480
