# Tracking validation set: 2 boxing sequences (validation seeds, synth.seeds.VALIDATION),
# 4 moving cameras, 250 frames like the README demo, Workbench 640x480, realistic bodies
# (~18 min per sequence on 2 cores). The robust tracker's settings are checked on it with
# BlazePose detections (the 100-frame calibration set has too few identity switches to
# choose on); never report numbers from it.
#   python -m synth.dataset specs/tracking_validation.yaml --out datasets/tracking_validation --workers 1
#   python benchmarks/tracking.py datasets/tracking_validation datasets/detector_calibration
name: tracking-validation
scenes: [boxing]
seeds: {start: 22000, count: 2}
cams: 4
engine: workbench
frames: 250
fps: 25
resolution: 640x480
