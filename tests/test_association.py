"""flex.people.association: the per-frame cross-view association (Viterbi over keep/exchange
bits), its epipolar evidence with and without cameras, and its scoring against the truth
(eval.identity).

A synthetic two-person scene (no Blender, no FLEX): 17 moving 3D points per person, 1.2 m
apart, seen by 4 static cameras 5 m away, projected exactly. Its numbers are exact or have
wide margins: the true pairing of tracks obeys the cameras' epipolar geometry to 1e-9 px,
the exchanged one misses it by a sizeable share of the body.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eval import identity as ID
from flex.people import association as AS
from geometry.camera import intrinsics, look_at, project_points

C, T = 4, 60


def _scene(seed: int = 0):
    """Two people's 3D joints (2, T, 17, 3) world metres, cameras dict (per-frame K, R, t)
    and their exact 2D (2, C, T, 17, 3) px + confidence 1."""
    rng = np.random.default_rng(seed)
    base = rng.uniform([-0.25, -0.15, 0.0], [0.25, 0.15, 1.7], size=(2, 17, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(2, 17, 1))
    amp = rng.uniform(0.05, 0.25, size=(2, 17, 3))
    t = np.arange(T)[None, :, None, None] / 25.0
    X = base[:, None] + amp[:, None] * np.sin(2 * np.pi * 0.7 * t + phase[:, None])
    X[0, ..., 0] -= 0.6
    X[1, ..., 0] += 0.6
    ang = np.deg2rad([10, 100, 190, 280])
    eye = np.stack([5 * np.cos(ang), 5 * np.sin(ang), np.full(C, 1.6)], -1)
    R, tt = look_at(eye, np.array([0.0, 0.0, 1.0]))
    cams = {"K": np.broadcast_to(intrinsics(800.0, 640, 480), (C, T, 3, 3)).copy(),
            "R": np.broadcast_to(R[:, None], (C, T, 3, 3)).copy(), "t": np.broadcast_to(tt[:, None], (C, T, 3)).copy()}
    uv, _ = project_points(X[:, None], cams["K"][None], cams["R"][None], cams["t"][None])  # (2, C, T, 17, 2)
    kp = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], -1)
    return X, cams, kp


def _tracks(kp, swap_views=(), swap_from: int = 0):
    """Per-view tracks (C arrays (2, T, 17, 3)): view c's tracks exchanged from frame
    ``swap_from`` on for c in ``swap_views`` (what a tracker's identity switch does)."""
    out = []
    for c in range(kp.shape[1]):
        tr = kp[:, c].copy()
        if c in swap_views:
            tr[:, swap_from:] = tr[::-1, swap_from:]
        out.append(tr)
    return out


def _truth(swap_views=(), swap_from: int = 0) -> np.ndarray:
    """(C, 2, T) the true person of each track's detection for :func:`_tracks`."""
    tid = np.broadcast_to(np.arange(2)[None, :, None], (C, 2, T)).copy()
    for c in swap_views:
        tid[c, :, swap_from:] = tid[c, ::-1, swap_from:]
    return tid


def test_hypotheses_and_states_are_consistent():
    """2**(C-1) hypotheses with view 0 kept; a full state and its complement map to the same one."""
    H = AS.hypotheses(C)
    assert H.shape == (8, C, 2) and (H[:, 0] == (0, 1)).all()
    st = AS._states(C)
    hos = AS._hyp_of_state(C)
    assert (hos[st.dot(1 << np.arange(C))] == hos[(1 - st).dot(1 << np.arange(C))]).all()
    for i, b in enumerate(st):  # the hypothesis of a state pairs the same tracks, relative to view 0
        A = AS.state_assignment(b ^ b[0])
        assert (A == H[hos[i]]).all()


def _view2_swapped_from_30() -> np.ndarray:
    """Evidence (H, T) favouring 'all kept' before frame 30 and 'view 2 exchanged' from
    frame 30 on, by 1 per frame (the other hypotheses cost 1 everywhere)."""
    H = AS.hypotheses(C)
    ev = np.ones((len(H), T))
    keep = int(np.flatnonzero((H[:, :, 0] == 0).all(1))[0])
    swap2 = int(np.flatnonzero((H[:, :, 0] == (0, 0, 1, 0)).all(1))[0])
    ev[keep, :30] = 0.0
    ev[swap2, 30:] = 0.0
    return ev


def test_viterbi_follows_a_tracker_swap_and_pays_for_it():
    """Evidence that favours 'view 2 exchanged' from frame 30 on by 1 per frame: with a
    switch cost of 5 the path switches once, at frame 30; with a cost above the 30 frames'
    total gain it never switches."""
    ev = _view2_swapped_from_30()
    bits, total = AS.viterbi(ev, switch_cost=5.0)
    assert (bits[:30] == 0).all() and (bits[30:] == (0, 0, 1, 0)).all() and total == pytest.approx(5.0)
    bits, total = AS.viterbi(ev, switch_cost=100.0)
    assert (bits == 0).all() and total == pytest.approx(30.0)


def test_a_swap_is_cheap_only_where_a_track_came_back():
    """As the camera-free setting: a view's tracks may change hands cheaply (25 here) in the 4
    frames from one where a track reappears after a gap, at 1000 elsewhere. Evidence for
    'view 2 exchanged' from frame 30 on, 1 per frame (30 frames: gain 30): followed when
    view 2's track 0 was missing at frames 27-29 (cost 25 at frame 30), not without the gap
    (it would cost 1000); a gap in view 1 makes no switch in view 2 cheap."""
    ev = _view2_swapped_from_30()
    cfg = AS.OverTime(switch_cost=1000.0, reacquire_switch_cost=25.0, warn_margin=1.0)
    _, _, kp = _scene()
    for gap_view, switched in ((2, True), (1, False), (None, False)):
        tracks = _tracks(kp)
        if gap_view is not None:
            tracks[gap_view][0, 27:30] = np.nan
        sc = AS.switch_costs(tracks, T, C, cfg)
        if gap_view is not None:
            assert (sc[30:34, gap_view] == 25.0).all() and sc[34, gap_view] == 1000.0 and sc[29, gap_view] == 1000.0
        dec = AS.associate_over_time(tracks, ev, cfg)
        if switched:
            assert (dec["bits"][:30] == 0).all() and (dec["bits"][30:] == (0, 0, 1, 0)).all()
        else:
            assert (dec["bits"] == 0).all()
    # one cost everywhere without tracks or without a reacquisition cost
    assert (AS.switch_costs(None, T, C, cfg) == 1000.0).all()
    assert (AS.switch_costs(_tracks(kp), T, C, AS.CALIBRATED) == AS.CALIBRATED.switch_cost).all()


def test_calibrated_evidence_picks_the_true_pairing_every_frame():
    """Exact 2D and exact cameras: the true pairing costs 0 (Sampson distance ~1e-9 px),
    every other pairing costs more in every frame; a tracker swap in view 1 at frame 25 is
    followed (frame accuracy 1.0, one switch)."""
    _, cams, kp = _scene()
    tracks = _tracks(kp)
    ev = AS.epipolar_evidence(tracks, cams)
    assert ev[0].max() < 1e-6 and (ev[1:].min(0) > 0.02).all()
    tracks = _tracks(kp, swap_views=(1,), swap_from=25)
    dec = AS.associate_over_time(tracks, AS.standardise(AS.epipolar_evidence(tracks, cams)), AS.CALIBRATED)
    sc = ID.score_over_time(dec["assign"], _truth((1,), 25))
    assert sc["frame_accuracy"] == 1.0 and list(dec["switches"]) == [0, 1, 0, 0] and not dec["low_confidence"]
    people = AS.stack_over_time(tracks, dec["assign"])
    assert np.allclose(people[0], kp[0]) and np.allclose(people[1], kp[1])


def test_selfcal_evidence_needs_no_cameras():
    """Without the cameras: a fundamental matrix fitted per window to the paired tracks
    explains the true pairing (mean truncated Sampson distance < 0.01 body sizes) and not
    an exchanged one (> 3x more) in every frame."""
    _, _, kp = _scene(1)
    ev = AS.selfcal_evidence(_tracks(kp))
    assert ev[0].max() < 0.01 and (ev[1:].min(0) > 3 * ev[0]).all()


def test_a_degenerate_window_has_no_fit_instead_of_an_error():
    """64 correspondences of one boxer's joints over a few frames of a validation sequence
    (tests/data/magsac_degenerate.npz) on which OpenCV 4.10's MAGSAC fails an assertion: the
    window gets no fit (None), so the association goes on. Where cv2 does fit them (another
    OpenCV), the helper returns that fit."""
    import cv2
    z = np.load(Path(__file__).parent / "data" / "magsac_degenerate.npz")
    p1, p2, thr = z["p1"], z["p2"], float(z["inlier_px"])
    try:
        F_cv, _ = cv2.findFundamentalMat(p1, p2, cv2.USAC_MAGSAC, thr, 0.999, 2000)
    except cv2.error:
        assert AS.fit_fundamental(p1, p2, thr) is None
    else:
        got = AS.fit_fundamental(p1, p2, thr)
        assert got is None if F_cv is None else np.array_equal(got, F_cv[:3])
    # a well-posed window still fits: two people's joints seen by two cameras
    _, _, kp = _scene(1)
    x0, x1 = kp[:, 0, :7, :, :2].reshape(-1, 2), kp[:, 1, :7, :, :2].reshape(-1, 2)
    F = AS.fit_fundamental(x0, x1, 1.0)
    assert F is not None and F.shape == (3, 3)
    assert np.median(AS._sampson(F, x0, x1)) < 0.1  # px: exact 2D, so the fit explains it


def test_wrong_detector_positions_cost_at_most_the_truncation():
    """A gross error (one view's detections thrown 200 px) costs the truncation, not its size."""
    _, cams, kp = _scene(2)
    bad = kp.copy()
    bad[:, 3, 10:20, :, :2] += 200.0
    ev = AS.epipolar_evidence(_tracks(bad), cams)
    assert ev.max() <= AS.EPIPOLAR_TRUNCATE + 1e-12
    # 3 of the 6 view pairs hold view 3: the true pairing then costs about half the truncation
    # (a joint thrown along its epipolar line costs less)
    assert 0.8 * AS.EPIPOLAR_TRUNCATE * 3 / 6 < ev[0, 10:20].min() <= AS.EPIPOLAR_TRUNCATE * 3 / 6 + 1e-12


def test_score_over_time_counts_frames_and_views():
    """One of 4 views given to the wrong person on 40 of 60 frames: frame accuracy
    1 - 40 / 240, that view 1/3 right (below 0.95: the view is wrong), cross-view accuracy 0.75."""
    assign = np.broadcast_to(np.array([0, 1])[None, None], (T, C, 2)).copy()
    assign[20:, 2] = (1, 0)
    sc = ID.score_over_time(assign, _truth())
    assert sc["frame_accuracy"] == pytest.approx(1 - 40 / 240)
    assert sc["view_accuracy"][2] == pytest.approx(1 / 3) and sc["cross_view_accuracy"] == 0.75
    assert sc["labels"] == [0, 1]


def test_oracle_over_time_is_right_everywhere():
    truth = _truth((1, 3), 17)
    sc = ID.score_over_time(ID.oracle_over_time(truth, 2), truth)
    assert sc["frame_accuracy"] == 1.0 and sc["cross_view_accuracy"] == 1.0


def test_path_margins_are_small_where_the_evidence_cannot_tell():
    """Evidence identical for every hypothesis in view 3's bit (a view that sees nobody):
    its margin is NaN or 0 and the decision is low-confidence; the other views' margins are large."""
    H = AS.hypotheses(C)
    ev = np.where((H[:, 1:3, 0] == 0).all(1)[:, None], 0.0, 1.0) * np.ones((1, T))
    dec = AS.associate_over_time(None, ev, AS.OverTime(switch_cost=5.0, warn_margin=10.0))
    m = dec["margins"]
    assert not (m[3] > 0) and m[1] > 10 and m[2] > 10 and dec["low_confidence"]


def test_selfcal_carries_the_geometry_through_a_lone_track():
    """Where a view sees one person only and the other person is a half-turn image of that
    one (two boxers in guard, to the extreme), a fundamental matrix fitted to the lone
    person explains the exchanged pairing exactly as well as the true one (the half-turned
    camera): within 10% in the gap's middle frames. Carried from the nearest window that sees
    both people, the geometry tells them apart: the exchanged pairing costs > 2.5x the true
    one there, and the true pairing's cost is unchanged (it is the same geometry)."""
    X, cams, _ = _scene(3)
    gap = slice(20, 50)
    X = X.copy()
    X[1, gap] = X[0, gap] * np.array([-1.0, -1.0, 1.0])  # person 1 = person 0 turned by 180 deg about z
    uv, _ = project_points(X[:, None], cams["K"][None], cams["R"][None], cams["t"][None])
    tracks = _tracks(np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], -1))
    tracks[1][1, gap] = np.nan  # view 1 loses person 1 for the gap
    h_x = 4  # view 1 exchanged, the others kept
    assert (AS.hypotheses(C)[h_x, :, 0] == [0, 1, 0, 0]).all()
    mid = slice(28, 45)  # inside the gap, away from its ends
    plain, carried = AS.selfcal_evidence(tracks, carry=False), AS.selfcal_evidence(tracks)
    assert np.abs(plain[h_x, mid] / plain[0, mid] - 1).max() < 0.1
    assert (carried[h_x, mid] > 2.5 * carried[0, mid]).all()
    assert np.abs(carried[0] - plain[0]).max() < 1e-6


def test_a_track_jumping_to_the_other_person_makes_a_switch_cheap():
    """A tracker that hands view 2's tracks over at frame 30 without a gap (the two people
    are 1.2 m apart, so each track jumps by about a body size): with ``jump_margin`` the
    switch there costs the reacquisition cost (25) and nowhere else, and the association
    follows evidence favouring the exchange by 1 per frame (gain 30); without it the switch
    costs 1000 and the path stays."""
    ev = _view2_swapped_from_30()
    _, _, kp = _scene()
    tracks = _tracks(kp, swap_views=(2,), swap_from=30)
    back, close = AS.handover_frames(tracks, jump_margin=0.2)
    assert not back.any() and np.argwhere(close).tolist() == [[30, 2]]
    for margin, switched in ((0.2, True), (None, False)):
        cfg = AS.OverTime(switch_cost=1000.0, reacquire_switch_cost=25.0, jump_margin=margin, warn_margin=1.0)
        sc = AS.switch_costs(tracks, T, C, cfg)
        assert (sc == 25.0).sum() == int(switched) and sc[30, 2] == (25.0 if switched else 1000.0)
        bits = AS.associate_over_time(tracks, ev, cfg)["bits"]
        assert (bits[:30] == 0).all() and (bits[30:] == ((0, 0, 1, 0) if switched else 0)).all()


def _turning_into_a_half_turn(seed: int) -> np.ndarray:
    """Exact 2D (2, C, T, 17, 3) of :func:`_scene` where person 1 turns into the half-turn
    image of person 0 (about the vertical axis) over frames 5-15 and stays so."""
    X, cams, _ = _scene(seed)
    X = X.copy()
    blend = np.clip((np.arange(T) - 5) / 10.0, 0.0, 1.0)[:, None, None]
    X[1] = (1 - blend) * X[1] + blend * X[0] * np.array([-1.0, -1.0, 1.0])
    uv, _ = project_points(X[:, None], cams["K"][None], cams["R"][None], cams["t"][None])
    return np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], -1)


@pytest.mark.parametrize("seed", [3, 4, 5, 6, 7, 8])
def test_selfcal_carries_the_geometry_its_stretch_prefers(seed):
    """Person 1 turns into the half-turn image of person 0 over frames 5-15 (boxers in
    guard, to the extreme), so the windows next to view 1's lone stretch (frames 35-59,
    person 1 unseen) cannot tell the true geometry from the half-turned one: both pairings'
    fitted matrices explain their frames to < 1e-4 body sizes. Frames 0-14 of the same
    stretch (no track of the views comes back or jumps in between) can, so the geometry
    carried into the lone stretch is the true one: the exchanged pairing costs > 2x the true
    one there (about 3x when every pair carries the true geometry: view 1's 3 pairs cost the
    truncation, 0.03, for the exchanged person against ~0, and truncation / 2 each for the
    unseen one). A stretch break at frame 15: the next test."""
    tracks = _tracks(_turning_into_a_half_turn(seed))
    tracks[1][1, 35:] = np.nan
    h_x = 4  # view 1 exchanged, the others kept
    assert (AS.hypotheses(C)[h_x, :, 0] == [0, 1, 0, 0]).all()
    plain = AS.selfcal_evidence(tracks, carry=False)
    assert plain[[0, h_x], 20:33].max() < 1e-4
    back, close = AS.handover_frames(tracks, AS.CAMERA_FREE.jump_margin)
    assert not back.any() and not close.any()
    carried = AS.selfcal_evidence(tracks)
    assert (carried[h_x, 40:] > 2.0 * carried[0, 40:]).all()


def test_stretch_choice_adds_the_gaps_of_linked_stretches():
    """Stretch 0 prefers the kept pairing's matrix (gap -1), stretches 1 and 2 cannot tell
    (gap 0). Linked, stretch 1's labels exchanged from stretch 0's and stretch 2's going on
    from stretch 1's, they take stretch 0's geometry in their own labels: 0, 1, 1. Unlinked,
    each stretch decides alone (0.5 > 0: the exchanged matrix; 0: the kept one)."""
    assert AS._stretch_choice(np.array([-1.0, 0.0, 0.0]), np.array([-1, 1, 0])).tolist() == [0, 1, 1]
    assert AS._stretch_choice(np.array([-1.0, 0.5, 0.0]), np.array([-1, -1, -1])).tolist() == [0, 1, 0]
    # a second group starts where a link is missing: its own gap decides it
    assert AS._stretch_choice(np.array([-1.0, 0.0, 2.0, 0.0]), np.array([-1, 1, -1, 1])).tolist() == [0, 1, 1, 0]


@pytest.mark.parametrize("seed", [3, 4, 5, 6, 7, 8])
@pytest.mark.parametrize("swapped", [False, True])
def test_selfcal_links_stretches_across_a_break(seed, swapped):
    """The scene of the test above with a stretch break at frame 15 in view 1, where person 1
    has just become person 0's half-turn image, so view 1's second stretch (its lone frames
    35-59 included) cannot tell the true geometry from the half-turned one. With or without
    view 1's tracker exchanging its tracks at the break, the geometry goes on across it, so
    the second stretch takes the first one's choice in its own labels: the wrong pairing
    costs > 2x the true one after frame 40 (2.3-2.8 on these seeds). Without the links
    (stretches deciding alone) seeds 3, 5, 6 and 7 carry the half-turned geometry in one of
    the two cases (ratios 0.7-1.4)."""
    tracks = _tracks(_turning_into_a_half_turn(seed), swap_views=(1,) if swapped else (), swap_from=15)
    tracks[1][1 - int(swapped), 35:] = np.nan  # the true person 1 unseen in view 1
    breaks = np.zeros((T, C), bool)
    breaks[15, 1] = True
    true_h, wrong_h = (4, 0) if swapped else (0, 4)  # 4: view 1 exchanged, the others kept
    assert (AS.hypotheses(C)[4, :, 0] == [0, 1, 0, 0]).all()
    ev = AS.selfcal_evidence(tracks, breaks=breaks)
    assert (ev[wrong_h, 40:] > 2.0 * ev[true_h, 40:]).all()
