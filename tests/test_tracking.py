"""Tests of flex.people.tracking (the nearest-pose and robust trackers, cross-view
association) and eval.identity (identity removal, identity metrics: motmetrics,
cross-checked on a case computed by hand; the oracle association).

All inputs are small constructed arrays whose expected answers are known exactly.
"""
from __future__ import annotations

import numpy as np
import pytest

from eval.identity import association_accuracy, identity_metrics, oracle_association, shuffle_people, switch_frames
from flex.people.tracking import associate_views, motion_disagreement, pose_distance, track_view, track_view_robust
from synth.detector_sim import simulate_detections

# a standing pose in px around its pelvis (x right, y down), 17 H36M joints
_TEMPLATE = np.array([
    [0, 0], [-10, 0], [-10, 40], [-10, 80], [10, 0], [10, 40], [10, 80],
    [0, -25], [0, -50], [0, -60], [0, -75], [15, -50], [20, -25], [22, 0],
    [-15, -50], [-20, -25], [-22, 0]], dtype=float)


def _people(xs, ys=None):
    """xs (S, C, T) pelvis x -> kp (S, C, T, 17, 3), exact template poses, confidence 1."""
    xs = np.asarray(xs, dtype=float)
    ys = np.full_like(xs, 200.0) if ys is None else np.broadcast_to(ys, xs.shape)
    kp = np.ones(xs.shape + (17, 3))
    kp[..., 0] = xs[..., None] + _TEMPLATE[:, 0]
    kp[..., 1] = ys[..., None] + _TEMPLATE[:, 1]
    return kp


def _crossing(T=12):
    # A moves right, B left; between t = 4 (A 180, B 210) and t = 5 (A 200, B 190) they
    # cross, and each last pose is nearer the other person: the tracker swaps them
    t = np.arange(T)
    return _people(np.stack([100 + 20 * t, 290 - 20 * t])[:, None])  # (2, 1, T, 17, 3)


def test_shuffle_people_drops_and_hides_ids():
    kp = _people(np.array([[[100.0] * 5], [[400.0] * 5]]))  # (2, 1, 5, 17, 3)
    kp[1, 0, 2, 3:] = (np.nan, np.nan, 0.0)  # subject 1 keeps 3 joints at t = 2: dropped
    kp[0, 0, 3, 4:] = (np.nan, np.nan, 0.0)  # subject 0 keeps 4 joints at t = 3: kept
    dets, ids = shuffle_people(kp, np.random.default_rng(0))
    assert len(dets) == 1 and len(dets[0]) == 5
    assert [len(i) for i in ids[0]] == [2, 2, 1, 2, 2]
    orders = set()
    for t in range(5):
        assert dets[0][t].shape == (len(ids[0][t]), 17, 3)
        np.testing.assert_array_equal(dets[0][t], kp[ids[0][t], 0, t])
        orders.add(tuple(ids[0][t]))
    assert orders >= {(0, 1)} or orders >= {(1, 0)}


def test_pose_distance_shared_joints_and_fallback():
    a = _people([[[100.0]]])[0, 0]  # (1, 17, 3)
    b = _people([[[130.0]]], [[[240.0]]])[0, 0]
    assert pose_distance(a, b)[0, 0] == pytest.approx(50.0)
    a2, b2 = a.copy(), b.copy()
    a2[0, 8:] = (np.nan, np.nan, 0.0)
    b2[0, :8] = (np.nan, np.nan, 0.0)  # no shared joint: centroid distance
    ca = np.mean(a2[0, :8, :2], axis=0)
    cb = np.mean(b2[0, 8:, :2], axis=0)
    assert pose_distance(a2, b2)[0, 0] == pytest.approx(np.linalg.norm(ca - cb))


def test_separated_people_no_switches():
    rng = np.random.default_rng(1)
    T = 40
    t = np.arange(T)
    xs = np.stack([np.stack([150 + 30 * np.sin(t / 7)] * 2), np.stack([450 - 30 * np.cos(t / 5)] * 2)])
    gt = _people(xs)[..., :2]  # (2, 2, T, 17, 2)
    kp = simulate_detections(gt, np.zeros(gt.shape[:-1], np.uint8), rng)
    dets, ids = shuffle_people(kp, rng)
    for c in range(2):
        tracks, assigned = track_view(dets[c])
        assert tracks.shape == (2, T, 17, 3) and assigned.shape == (2, T)
        m = identity_metrics(assigned, ids[c])
        assert m["id_switches"] == 0 and m["idf1"] == 1.0 and m["mota"] == 1.0
        # left to right at frame 0: track 0 is the left person, subject 0
        truth = np.array([[ids[c][tt][assigned[k, tt]] for tt in range(T)] for k in range(2)])
        np.testing.assert_array_equal(truth, [[0] * T, [1] * T])
        np.testing.assert_array_equal(tracks[0], kp[0, c])


def test_crossing_gives_the_constructed_swap():
    kp = _crossing()
    dets, ids = shuffle_people(kp, np.random.default_rng(2))
    tracks, assigned = track_view(dets[0])
    truth = np.array([[ids[0][t][assigned[k, t]] for t in range(12)] for k in range(2)])
    np.testing.assert_array_equal(truth[0], [0] * 5 + [1] * 7)
    np.testing.assert_array_equal(truth[1], [1] * 5 + [0] * 7)
    m = identity_metrics(assigned, ids[0])
    assert m["id_switches"] == 2  # each identity changes track once
    # best matching keeps the 7 swapped frames: IDTP 14, IDFP = IDFN = 10 -> 28 / 48
    assert (m["idtp"], m["idfp"], m["idfn"]) == (14, 10, 10)
    assert m["idf1"] == pytest.approx(28 / 48)
    assert m["mota"] == pytest.approx(1 - 2 / 24)


def test_gap_is_bridged_within_max_gap():
    T = 12
    kp = _people(np.array([[[100.0 + 2 * t for t in range(T)]], [[400.0 - 2 * t for t in range(T)]]]))
    kp[0, 0, 4:7] = (np.nan, np.nan, 0.0)  # subject 0 missed for 3 frames
    dets, ids = shuffle_people(kp, np.random.default_rng(3))
    tracks, assigned = track_view(dets[0], max_gap=3)
    assert (assigned[0, 4:7] == -1).all() and np.isnan(tracks[0, 4:7, :, :2]).all()
    assert (tracks[0, 4:7, :, 2] == 0).all()
    np.testing.assert_array_equal(tracks[0, 7:], kp[0, 0, 7:])
    np.testing.assert_array_equal(tracks[1], kp[1, 0])
    m = identity_metrics(assigned, ids[0])
    assert m["id_switches"] == 0 and m["idf1"] == 1.0


def test_max_gap_expiry_changes_the_answer():
    # subject 0 (left, track 0) is missed for 3 frames while subject 1 walks over to where
    # it was; when 0 reappears on the right, a bridged track 0 (last pose at x = 100)
    # grabs subject 1 (x = 120): a swap. With max_gap = 2 track 0 has expired and is free,
    # so subject 1 stays on its own live track and subject 0 restarts track 0.
    xs1 = [500, 500, 500, 500, 500, 420, 340, 260, 120]
    xs0 = [100, 100, 100, 100, 100, 0, 0, 0, 480]
    kp = _people(np.array([[xs0], [xs1]], dtype=float))
    kp[0, 0, 5:8] = (np.nan, np.nan, 0.0)
    dets, ids = shuffle_people(kp, np.random.default_rng(4))
    for max_gap, switches in ((3, 2), (2, 0)):
        _, assigned = track_view(dets[0], max_gap=max_gap)
        assert identity_metrics(assigned, ids[0])["id_switches"] == switches


def test_identity_metrics_hand_made_case():
    # frame: rows of true ids, track 0's row, track 1's row
    true_id = [np.array(r) for r in ([0, 1], [0, 1], [1, 0], [0, 1], [0, 1], [0])]
    assigned = np.array([[0, 0, 1, 1, -1, 0],
                         [1, 1, 0, 0, 0, -1]])
    # matched ids: track 0 -> 0 0 0 1 - 0 ; track 1 -> 1 1 1 0 0 -
    # objects 11, matched 10 (7 plain matches + 3 switches), misses 1 (id 1 at t = 4), no FP
    # switches: id 0 t0-2 trk0, t3 trk1 (1), t4 trk1, t5 trk0 (2); id 1 t3 trk0 (3) -> 3
    # IDF1: counts trk0: id0 4, id1 1; trk1: id1 3, id0 2 -> IDTP 7, IDFN 11 - 7 = 4,
    #       IDFP 10 - 7 = 3, IDF1 = 14 / 21
    m = identity_metrics(assigned, true_id)
    assert (m["num_objects"], m["num_matches"], m["num_misses"], m["num_false_positives"]) == (11, 10, 1, 0)
    assert m["id_switches"] == 3
    assert (m["idtp"], m["idfn"], m["idfp"]) == (7, 4, 3)
    assert m["idf1"] == pytest.approx(2 / 3)
    assert m["mota"] == pytest.approx(1 - (1 + 0 + 3) / 11)


def test_false_detection_is_a_false_positive_not_two_switches():
    # one view, 6 frames: subject 1 at x = 100 (track 0), subject 0 at x = 300 (track 1);
    # at t = 3 both are missed and the only detection is a "person" at x = 160 made of
    # parts of both, which the detector labelled subject 0 (BlazePose's tracked boxes are
    # labelled by pose, every detection gets a label); the nearest-pose rule gives it to
    # track 0 (60 px from its last pose, 140 from track 1's)
    from eval.detection_error import matches_person
    xs = np.array([[[300.0] * 6], [[100.0] * 6]])
    j2 = _people(xs)[..., :2]  # (2, 1, 6, 17, 2) the truth
    kp = _people(xs)
    kp[:, 0, 3] = (np.nan, np.nan, 0.0)
    kp[0, 0, 3] = _people(np.array([[[160.0]]]))[0, 0, 0]
    kp[1, 0, 2, :, 0] += 16.0  # 16 px off (0.1 body sizes): a real, if poor, detection
    ok = matches_person(kp, j2)
    # body size: the template's diagonal, hypot(44, 155) = 161 px; gate 0.2 x 161 = 32 px:
    # the false detection is 140 px from subject 0's joints, the poor one 16 px from its own
    assert ok[:, 0, [0, 1, 2, 4, 5]].all() and not ok[0, 0, 3] and not ok[1, 0, 3]
    for unmatched, switches, fp in ((None, 2, 0), (~ok, 0, 1)):
        dets, ids = shuffle_people(kp, np.random.default_rng(0), unmatched=unmatched)
        assert ids[0][3].tolist() == ([0] if unmatched is None else [-1])
        _, asg = track_view(dets[0], n_tracks=2)
        assert asg[:, 3].tolist() == [0, -1]  # track 0 takes the false detection
        m = identity_metrics(asg, ids[0])
        # scored as subject 0: subject 0 moves to track 0 at t = 3 and back at t = 4 (2
        # switches, none real); scored as nobody: one false positive, no switch
        assert m["id_switches"] == switches and m["num_false_positives"] == fp
        assert switch_frames(asg, ids[0]) == ([3, 4] if switches else [])  # the detour and the return
    with pytest.raises(ValueError, match="unmatched"):
        shuffle_people(kp, 0, unmatched=np.zeros((2, 1, 5), bool))


def _views_with_offsets(C, T=6):
    """Per-subject true tracks: subject s sits at y = 100 + 150 s in every view."""
    x = np.arange(C * 2 * T, dtype=float).reshape(2, C, T) % 50 + 100
    kp = _people(x, np.array([100.0, 250.0])[:, None, None])  # (2, C, T, 17, 3)
    return kp


def _consistency(subjects):
    """Spread across views of each subject's mean y: 0 when every view agrees."""
    return float(sum(np.var(np.nanmean(s[..., 1], axis=(1, 2))) for s in subjects))


def test_associate_views_finds_the_minimal_hypothesis():
    C = 4
    kp = _views_with_offsets(C)
    swap = [False, True, False, True]
    views = [kp[::-1, c] if sw else kp[:, c] for c, sw in enumerate(swap)]
    calls = []

    def score(subjects):
        calls.append(1)
        assert len(subjects) == 2 and subjects[0].shape == (C, 6, 17, 3)
        return _consistency(subjects)

    subjects, assignment = associate_views(views, score, return_assignment=True)
    assert len(calls) == 2 ** (C - 1)
    np.testing.assert_array_equal(assignment, [[0, 1], [1, 0], [0, 1], [1, 0]])
    np.testing.assert_array_equal(subjects[0], kp[0])
    np.testing.assert_array_equal(subjects[1], kp[1])
    # view 0 swapped as well: same partition, subjects labelled by view 0's tracks
    views2 = [kp[::-1, c] if not sw else kp[:, c] for c, sw in enumerate(swap)]
    subjects2 = associate_views(views2, score)
    np.testing.assert_array_equal(subjects2[0], kp[1])


def _punching(T, punch_frames, seed):
    """(T, 17, 3) template pose whose right wrist jabs out (+40 px) at the given frames."""
    rng = np.random.default_rng(seed)
    kp = _people(np.full((1, 1, T), 300.0))[0, 0].copy()
    for f in punch_frames:
        kp[f:f + 3, 16, 0] -= np.array([20.0, 40.0, 20.0])[: T - f]
    kp[..., :2] += rng.normal(0, 0.3, kp[..., :2].shape)
    return kp


def test_motion_disagreement_same_person_vs_other():
    """The same motion seen in two views (one view mirrored, half the size, shifted) agrees
    almost perfectly (correlation of the speed series ~ 1 -> score ~ -1); the motion of a
    person punching at other moments does not (score > -0.3)."""
    T = 60
    a, b = _punching(T, [5, 25, 45], 0), _punching(T, [15, 35], 1)
    a2 = a.copy()
    a2[..., 0], a2[..., 1] = 500 - 0.5 * a[..., 0], 0.5 * a[..., 1] + 40  # another view of a
    assert motion_disagreement(np.stack([a, a2])) < -0.9
    assert motion_disagreement(np.stack([a, b])) > -0.3
    gone = a2.copy()
    gone[..., 2] = 0  # view never detects the person: no common frames
    assert np.isnan(motion_disagreement(np.stack([a, gone])))


def test_associate_views_standardises_several_cues():
    """With C = 3 views and 2 tracks there are 4 hypotheses, scored in a fixed order. Cue A
    prefers hypothesis 1, cue B hypothesis 0; standardised (z-scores, computed by hand:
    sums -0.16, -0.04, -0.12, +0.32) hypothesis 0 wins, whatever the cues' scales (a raw
    sum of 1e6 A + 1e-6 B would pick 1). A constant cue drops out: (A, 7) picks A's choice."""
    C = 3
    kp = _views_with_offsets(C)
    views = [kp[:, c] for c in range(C)]
    A, B = [3.0, 0.0, 2.0, 2.5], [0.0, 3.0, 1.0, 1.0]

    def cues(fn):
        calls = iter(range(4))
        return lambda subjects: fn(next(calls))
    hyp_order = [np.array([[0, 1], [a, 1 - a], [b, 1 - b]]) for a in (0, 1) for b in (0, 1)]
    for scale in (1.0, 1e6):
        _, got = associate_views(views, cues(lambda i: (scale * A[i], B[i] / scale)), return_assignment=True)
        np.testing.assert_array_equal(got, hyp_order[0])
    _, got = associate_views(views, cues(lambda i: 1e6 * A[i] + 1e-6 * B[i]), return_assignment=True)
    np.testing.assert_array_equal(got, hyp_order[1])
    _, got = associate_views(views, cues(lambda i: (A[i], 7.0)), return_assignment=True)
    np.testing.assert_array_equal(got, hyp_order[1])


def test_oracle_association_and_accuracy():
    C, T = 3, 8
    t = np.arange(T)
    xs = np.stack([np.stack([150 + 3 * t] * C), np.stack([450 - 3 * t] * C)])
    kp = _people(xs, np.array([100.0, 250.0])[:, None, None])
    dets, ids = shuffle_people(kp, np.random.default_rng(5))
    tracked = [track_view(dets[c]) for c in range(C)]
    # scramble the track order of view 1 so the oracle has something to undo
    views = [tr for tr, _ in tracked]
    assigned = [a for _, a in tracked]
    views[1], assigned[1] = views[1][::-1], assigned[1][::-1]
    subjects, oracle = oracle_association(views, assigned, ids, return_assignment=True)
    np.testing.assert_array_equal(oracle, [[0, 1], [1, 0], [0, 1]])
    for s in range(2):
        np.testing.assert_array_equal(subjects[s], kp[s])
    chosen = associate_views(views, _consistency, return_assignment=True)[1]
    assert association_accuracy(chosen, oracle) == 1.0
    assert association_accuracy(oracle[:, ::-1], oracle) == 1.0  # global relabelling
    wrong = oracle.copy()
    wrong[2] = wrong[2, ::-1]
    assert association_accuracy(wrong, oracle) == pytest.approx(2 / 3)


# --- the robust tracker and appearance -------------------------------------------------------
def _feats(T, n=2):
    """Per person a distinct appearance descriptor (parts: upper, lower), constant over time."""
    from flex.people.appearance import N_FEATURES, PART_BINS
    f = np.zeros((n, T, N_FEATURES))
    for s in range(n):
        f[s, :, s] = 1.0                       # upper body: hue bin s
        f[s, :, PART_BINS + 5 + s] = 1.0       # lower body: another bin
    return f


def test_robust_tracker_keeps_ids_through_a_crossing_with_a_miss():
    # the constructed crossing (the naive rule swaps the two people at t = 5) with person B
    # missed at t = 4 and 5: appearance re-identifies both; the naive tracker swaps
    kp = _crossing(12)
    kp[1, 0, 4:6] = (np.nan, np.nan, 0.0)
    feats = _feats(12)[:, None]                # (2, 1, T, F)
    dets, ids, f = shuffle_people(kp, np.random.default_rng(3), features=feats)
    _, asg_naive = track_view(dets[0], n_tracks=2)
    assert identity_metrics(asg_naive, ids[0])["id_switches"] >= 1
    _, asg = track_view_robust(dets[0], f[0], n_tracks=2)
    m = identity_metrics(asg, ids[0])
    assert m["id_switches"] == 0 and m["idf1"] == pytest.approx(1.0)


def test_robust_tracker_without_features_uses_motion():
    # no appearance: the constant-velocity prediction carries both people through the
    # crossing that fools the nearest-last-pose rule
    kp = _crossing(12)
    dets, ids = shuffle_people(kp, np.random.default_rng(0))
    _, asg = track_view_robust(dets[0], None, n_tracks=2)
    assert identity_metrics(asg, ids[0])["id_switches"] == 0
    _, asg_naive = track_view(dets[0], n_tracks=2)
    assert identity_metrics(asg_naive, ids[0])["id_switches"] == 2  # the constructed swap, both identities


def test_robust_tracker_re_identifies_after_a_long_gap():
    # person B leaves for 20 frames (> max_gap) and comes back far away: re-identified by
    # appearance, not taken by a new/left-over slot at random
    T = 40
    xs = np.stack([np.full(T, 100.0), np.full(T, 400.0)])
    xs[1, 25:] = 250.0
    kp = _people(xs[:, None])
    kp[1, 0, 5:25] = (np.nan, np.nan, 0.0)
    dets, ids, f = shuffle_people(kp, np.random.default_rng(1), features=_feats(T)[:, None])
    _, asg = track_view_robust(dets[0], f[0], n_tracks=2)
    assert identity_metrics(asg, ids[0])["id_switches"] == 0


def test_appearance_distance_and_descriptor():
    import cv2

    from flex.people.appearance import N_FEATURES, describe, distance
    a = _feats(1)[0, 0]
    b = _feats(1)[1, 0]
    assert distance(a, a) == pytest.approx(0.0, abs=1e-9)
    assert distance(a, b) == pytest.approx(1.0)           # disjoint histograms
    half = a.copy()
    half[N_FEATURES // 2:] = np.nan                        # lower body unseen: upper part only
    assert distance(half, b) == pytest.approx(1.0) and distance(half, a) == pytest.approx(0.0, abs=1e-9)
    assert np.isnan(distance(np.full(N_FEATURES, np.nan), a))
    # rendered colours: a red top over blue trousers vs a blue top over red trousers; the same
    # outfit 30% darker (another view's lighting) stays close
    img = np.zeros((100, 100, 3), np.uint8)
    img[:50] = (30, 30, 200)    # BGR red
    img[50:] = (200, 60, 20)    # BGR blue
    upper = np.zeros((100, 100), bool)
    upper[10:40, 30:70] = True
    lower = np.zeros((100, 100), bool)
    lower[60:90, 30:70] = True
    d1 = describe(img, {"upper": upper, "lower": lower})
    d2 = describe(img, {"upper": lower, "lower": upper})
    dark = describe((img * 0.7).astype(np.uint8), {"upper": upper, "lower": lower})
    assert distance(d1, d2) > 0.9
    assert distance(d1, dark) < 0.2
    assert cv2 is not None


def test_associate_views_appearance_cue_finds_the_swap():
    # view 1's tracks are stored in the other order; poses identical (no pose cue), the
    # appearance cue alone must find the swap
    from flex.people.tracking import appearance_disagreement
    T = 10
    kp = _people(np.stack([np.full((2, T), 100.0), np.full((2, T), 300.0)]))  # (2, 2, T, 17, 3)
    f = _feats(T)
    views = [kp[:, 0], kp[::-1, 1]]
    feats = [f, f[::-1]]
    _, asg = associate_views(views, lambda subj, sf: sum(appearance_disagreement(x) for x in sf),
                             return_assignment=True, features_per_view=feats)
    np.testing.assert_array_equal(asg, [[0, 1], [1, 0]])
