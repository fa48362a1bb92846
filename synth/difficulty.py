"""Land a sequence in a requested occlusion band by searching camera rigs.

The subjects' motion is fixed by (scene, seed): changing the choreography would change
the motion the user asked for. What the search varies is how the scene is filmed: the
rig's two occlusion knobs (``synth.cameras.make_rig``: ``difficulty`` moves cameras to
eye level with tight framing or up high with loose framing; ``axis_pull`` turns the
camera slots toward the line through the pair, where one person hides the other, or
toward its perpendicular) and the rig's random stream. Every try is seeded by
(scene, seed, cameras, "occlusion", try), so the same request always makes the same
search and the same files.

Search (at most ``max_tries`` labels-only builds, ~0.1-2 s each):

1. the plain rig (knobs 0, the stream a run without ``--occlusion`` uses), then the four
   corners of the knob square; stop at the first try that lands;
2. otherwise step between the closest tries on either side of the aim (a secant step on
   ``occluded_share``, at most 6), each with a fresh stream; without such a bracket, try
   the edge midpoints of the knob square, then the best knobs with fresh streams;
3. keep the try that lands closest to the aim, else the one that misses least, and record
   every try, so a user sees what was reachable.
"""
from __future__ import annotations

import sys

from .motion.library import Scene
from .occlusion import Difficulty, band_of, occlusion_stats
from .sequence import Sequence, build_sequence

DEFAULT_MAX_TRIES = 12
_FIRST_TRIES = [(0.0, 0.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)]
_EDGE_TRIES = [(0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0), (0.5, 1.0), (0.5, -1.0), (-0.5, 1.0), (-0.5, -1.0)]
_MAX_SECANTS = 6


def _try(scene, n_cams, image_size, distortion, k, d, p):
    stream = () if k == 0 else ("occlusion", k)
    seq = build_sequence(scene, n_cams, image_size=image_size, distortion=distortion,
                         rig_difficulty=d, rig_axis_pull=p, rig_stream=stream)
    return seq, occlusion_stats(seq.visibility, scene.fps)


def search_sequence(scene: Scene, n_cams: int, difficulty, image_size=(640, 480), distortion: bool = False,
                    max_tries: int = DEFAULT_MAX_TRIES, verbose: bool = False) -> Sequence:
    """Build the sequence of ``scene`` whose occlusion lands in ``difficulty`` (a band name,
    a target share, or a :class:`synth.occlusion.Difficulty`). The result's
    ``occlusion_search`` records the request, every try and whether it landed; its
    ``label`` is the request (the folder becomes ``<scene>_s<seed>_<label>``)."""
    want = Difficulty.parse(difficulty)
    if not isinstance(max_tries, int) or max_tries < 1:
        raise ValueError(f"max_tries must be a positive int, got {max_tries!r}")
    aim = want.centre
    tries, best = [], None  # best: (key, seq, index, stats)

    def run(d, p):
        nonlocal best
        k = len(tries)
        seq, st = _try(scene, n_cams, image_size, distortion, k, round(d, 4), round(p, 4))
        miss, key = _rank(want, st)
        tries.append({"try": k, "difficulty": round(d, 4), "axis_pull": round(p, 4),
                      "occluded_share": st["occluded_share"], "longest_le1_run_s": st["longest_le1_run_s"],
                      "landed": miss == 0.0})
        if best is None or key < best[0]:
            best = (key, seq, k, st)
        if verbose:
            print(f"  occlusion try {k}: knobs ({d:+.2f}, {p:+.2f}) -> occluded {st['occluded_share']:.3f}"
                  f"{' (lands)' if miss == 0 else ''}", file=sys.stderr)
        return miss == 0.0

    for d, p in _FIRST_TRIES[:max_tries]:
        if run(d, p):
            break
    edges = list(_EDGE_TRIES)
    secants = 0
    while not any(t["landed"] for t in tries) and len(tries) < max_tries:
        below = [t for t in tries if t["occluded_share"] < aim]
        above = [t for t in tries if t["occluded_share"] >= aim]
        if below and above and secants < _MAX_SECANTS:
            lo = max(below, key=lambda t: t["occluded_share"])
            hi = min(above, key=lambda t: t["occluded_share"])
            w = (aim - lo["occluded_share"]) / max(hi["occluded_share"] - lo["occluded_share"], 1e-6)
            w = min(max(w, 0.15), 0.85)  # keep off the ends: a bracket end was already tried
            d = lo["difficulty"] + w * (hi["difficulty"] - lo["difficulty"])
            p = lo["axis_pull"] + w * (hi["axis_pull"] - lo["axis_pull"])
            secants += 1
        elif edges:  # no usable bracket: other parts of the knob square
            d, p = edges.pop(0)
        else:  # the aim is outside what the knobs reach: the best knobs, a fresh stream
            b = tries[best[2]]
            d, p = b["difficulty"], b["axis_pull"]
        run(d, p)

    return _chosen(want, best, tries, max_tries)


def _rank(want: Difficulty, st: dict) -> tuple[float, tuple]:
    """A try's miss (0 = it lands) and its sort key: landed tries first, nearest the band's
    aim among them, else the smallest miss."""
    miss = want.miss(st)
    return miss, (miss > 0, miss if miss > 0 else abs(st["occluded_share"] - want.centre))


def _chosen(want: Difficulty, best, tries: list, max_tries: int, **extra):
    """The best try's sequence with its ``occlusion_search`` record and label."""
    _, seq, k, st = best
    seq.occlusion_search = {"requested": str(want), "aim_occluded_share": want.centre, "landed": tries[k]["landed"],
                            "band": band_of(st), "chosen_try": k, "max_tries": max_tries, "tries": tries, **extra}
    seq.label = str(want)
    return seq


#: the headings a fixed rig's occlusion search tries, in this order (degrees): the four
#: quarters first, then the eighths, then the sixteenths
RIG_HEADINGS_DEG = (0.0, 90.0, 180.0, 270.0, 45.0, 135.0, 225.0, 315.0, 22.5, 112.5, 202.5, 292.5,
                    67.5, 157.5, 247.5, 337.5)


def search_rig_heading(scene: Scene, film, difficulty, max_tries: int = DEFAULT_MAX_TRIES,
                       verbose: bool = False) -> Sequence:
    """:func:`search_sequence` for a fixed rig (``synth.render --rig``): ``film(heading_deg)``
    returns the sequence with the rig turned about the vertical through the stage by that
    heading; the headings of :data:`RIG_HEADINGS_DEG` are tried in order (at most
    ``max_tries``) until one lands, else the closest is kept. ``occlusion_search`` records
    every try as search_sequence does, with ``heading_deg`` instead of the rig knobs."""
    want = Difficulty.parse(difficulty)
    if not isinstance(max_tries, int) or max_tries < 1:
        raise ValueError(f"max_tries must be a positive int, got {max_tries!r}")
    tries, best = [], None
    for k, heading in enumerate(RIG_HEADINGS_DEG[:max_tries]):
        seq = film(heading)
        st = occlusion_stats(seq.visibility, scene.fps)
        miss, key = _rank(want, st)
        tries.append({"try": k, "heading_deg": heading, "occluded_share": st["occluded_share"],
                      "longest_le1_run_s": st["longest_le1_run_s"], "landed": miss == 0.0})
        if best is None or key < best[0]:
            best = (key, seq, k, st)
        if verbose:
            print(f"  occlusion try {k}: heading {heading:g} deg -> occluded {st['occluded_share']:.3f}"
                  f"{' (lands)' if miss == 0 else ''}", file=sys.stderr)
        if miss == 0.0:
            break
    return _chosen(want, best, tries, max_tries, searched="heading of the people in a fixed rig (--rig)")
