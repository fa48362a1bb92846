# Detector calibration and validation set: 3 scenes x 2 validation seeds (synth.seeds.CALIBRATION),
# 4 moving cameras, Workbench 640x480, realistic bodies (~2.5 min per sequence on 2 cores).
# benchmarks/calibrate_detector.py renders it (resumable), runs mediapipe on it and fits the
# simulated detector's "calibrated" profile; the robust tracker's and the association's
# settings were chosen on it too. Never report numbers from it (test seeds are 30000+).
#   python -m synth.dataset specs/detector_calibration.yaml --out datasets/detector_calibration --workers 1
name: detector-calibration
scenes: [boxing, dance, crossing]
seeds: {start: 21000, count: 2}
cams: 4
engine: workbench
frames: 100
fps: 25
resolution: 640x480
