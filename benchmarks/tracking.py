"""Per-view identity tracking on real detections: the paper's naive rule against the robust tracker.

    python benchmarks/tracking.py ROOT [ROOT ...] [--detector mediapipe] [--set FIELD=VALUE ...]
                                  [--events] [--json FILE]

Each ROOT is a rendered sequence or a folder of them. The detections (mediapipe with tracked
boxes by default; cached beside each sequence, so a second run takes seconds) lose their
identities exactly as in ``eval.run`` (same shuffle seed), and every view is tracked by
``flex.people.tracking.track_view`` (naive) and ``track_view_robust`` with its shipped settings
and with each ``--set`` variant (a field of ``flex.people.tracking.RobustTracking``; several
``--set`` in one argument separated by commas form one variant, e.g.
``--set w_appearance=1,gate_pose=0.8``). Prints the ID switches per view and IDF1, the
total and worst view per tracker, and, with ``--events``, the frames where a true
identity changed track (to look at in the overlay videos).

Choose settings on validation seeds only (``synth.seeds.VALIDATION``: the tracking
validation set ``specs/tracking_validation.yaml`` and the calibration set); each sequence's
namespace is printed beside it.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def parse_variant(text: str):
    """'a=1,b=0.5' -> RobustTracking with those fields replaced (types from the defaults)."""
    from flex.people.tracking import RobustTracking
    base = RobustTracking()
    types = {f.name: type(getattr(base, f.name)) for f in fields(base)}
    kw = {}
    for item in text.split(","):
        key, sep, val = item.partition("=")
        if not sep or key not in types:
            raise SystemExit(f"error: --set {text!r}: expected FIELD=VALUE with FIELD one of {', '.join(types)}")
        typ = types[key]
        try:
            kw[key] = (val.lower() in ("1", "true", "yes")) if typ is bool else typ(val)
        except ValueError:
            raise SystemExit(f"error: --set {key}={val!r}: expected a {typ.__name__}")
    return replace(base, **kw)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("roots", nargs="+", help="sequence folders or folders of sequences (rendered)")
    p.add_argument("--detector", default="mediapipe", help="2D source as eval.run --detector (default mediapipe)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE[,FIELD=VALUE]",
                   help="a variant of the robust tracker's settings (repeatable)")
    p.add_argument("--events", action="store_true", help="print the frames of every ID switch")
    p.add_argument("--labels-as-given", action="store_true",
                   help="score every detection as the person the detector labelled it (before 2026-12-18: "
                        "false detections counted as that person's ID switches)")
    p.add_argument("--json", default=None, help="write the per-view numbers here")
    a = p.parse_args()

    from flex.people.tracking import RobustTracking
    variants = {"naive": None, "robust": RobustTracking()}
    for text in a.set:
        variants[text] = parse_variant(text)

    from eval.mediapipe_detector import NoViews
    from eval.pipeline import EvalConfig, hide_identities, run_detector
    from eval.identity import identity_metrics, switch_frames
    from flex.people.tracking import track_views
    from synth.io import read_sequence
    from synth.seeds import namespace

    seqs = []
    for r in map(Path, a.roots):
        if (r / "meta.json").is_file():
            seqs.append(r)
        elif r.is_dir():
            seqs += sorted(q for q in r.iterdir() if (q / "meta.json").is_file())
        else:
            raise SystemExit(f"error: {r} is neither a sequence (meta.json) nor a folder of sequences")
    if not seqs:
        raise SystemExit(f"error: no sequences under {', '.join(a.roots)}")
    cfg = EvalConfig(detector=a.detector)
    result = {name: {} for name in variants}
    for q in seqs:
        d = read_sequence(q)
        try:
            kp, info = run_detector(d, cfg)
        except NoViews as e:
            print(f"{q.name}: skipped ({e})")
            continue
        S = kp.shape[0]
        dets, true_id, feats = hide_identities(d, kp, cfg, info.get("appearance"), score_false_detections=not a.labels_as_given)
        ns = namespace(int(d.meta.get("seed", -1))) if "seed" in d.meta else "?"
        print(f"{q.name} ({ns} seed, {len(dets)} views x {len(dets[0])} frames)")
        for name, rc in variants.items():
            per_view = []
            for c, (_, asg) in enumerate(track_views(dets, feats, n_tracks=S, robust=rc)):
                m = identity_metrics(asg, true_id[c])
                per_view.append({"id_switches": m["id_switches"], "idf1": m["idf1"],
                                 "switch_frames": switch_frames(asg, true_id[c])})
            result[name][q.name] = per_view
            sw = [v["id_switches"] for v in per_view]
            print(f"  {name:28s} ID switches per view {sw} (total {sum(sw)}), IDF1 "
                  f"{np.mean([v['idf1'] for v in per_view]):.3f}")
            if a.events:
                for c, v in enumerate(per_view):
                    if v["switch_frames"]:
                        print(f"    view {c}: switches at frames {v['switch_frames']}")
    print("\ntracker                      total  worst view  sequences with a view > 4")
    for name, per_seq in result.items():
        sw = [v["id_switches"] for pv in per_seq.values() for v in pv]
        bad = sum(max(v["id_switches"] for v in pv) > 4 for pv in per_seq.values())
        print(f"{name:28s} {sum(sw):5d}  {max(sw, default=0):10d}  {bad}/{len(per_seq)}")
    if a.json:
        Path(a.json).write_text(json.dumps({"detector": a.detector, "variants": {k: (None if v is None else vars(v))
                                                                                 for k, v in variants.items()},
                                            "per_view": result}, indent=1))
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
