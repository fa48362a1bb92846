"""Evaluator: detections, tracking, reconstruction, baselines, metrics and reports."""
