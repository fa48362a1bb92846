"""Videos or detections -> people in 3D, without ground truth: the detection loop
(:mod:`.detector`, BlazePose in tracked crops; :mod:`.appearance`, clothing colours), the
per-view trackers and the whole-sequence cross-view association (:mod:`.tracking`), the
per-frame association over time (:mod:`.association`), the stages tracks -> people -> FLEX
(:mod:`.reconstruct`), the video command (:mod:`.video`, ``python -m flex.video``) and its
``--calib`` check against a calibration (:mod:`.calibrated`).

Used by ``python -m flex.video`` and by the evaluator (``eval.pipeline``), which adds the
ground truth, the baselines and the scoring. Nothing here reads ground truth
(tests/test_layering.py checks it).
"""
