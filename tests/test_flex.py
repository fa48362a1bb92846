"""The FLEX network: FK layer, view-order invariance, gradients, training, inference API."""
import numpy as np
import pytest
import torch

from flex.api import RECEPTIVE_FIELD, FlexReconstructor, load
from flex.losses import LossWeights, discriminator_loss, generator_losses
from flex.model import PRED_JOINTS, Flex, FlexConfig, JointDiscriminators, is_grown_layer
from geometry.rotations import quat_identity
from geometry.skeleton import MEAN_BONES_1P75, N_RIG

torch.manual_seed(0)
B, K, T = 2, 3, 24
#: measured on the shipped weights (see assets/flex_default.md), with ~25% headroom
BUNDLED_BOUND_MM = 100.0  # measured 77.5 mm with the 30,000-step weights (subject-centred frame; untrained: ~300)
#: the same with the multi-view 2D fit (flex.fit): measured 21.4 mm with its default 300 steps (600: 10.8)
BUNDLED_FIT_BOUND_MM = 30.0


def _inputs(b=B, k=K, t=T):
    g = torch.Generator().manual_seed(1)
    x = torch.randn(b, k, t, 17, 3, generator=g)
    return x, torch.zeros(b, k, t), torch.ones(b, k, t, dtype=torch.bool)


def test_fk_layer_identity_gives_rest_pose_in_camera_frame():
    """Identity rotations and mean bones: the H36M rest pose (legs 0.896 m below the pelvis
    along the body's -Z, which the root rotation maps into the camera frame)."""
    bones = torch.tensor(MEAN_BONES_1P75, dtype=torch.float32)[None]
    local = torch.tensor(quat_identity((1, 1, N_RIG)), dtype=torch.float32)
    root = torch.eye(3)[None, None, None]
    j = Flex.fk(local, root, bones)[0, 0, 0]
    assert torch.allclose(j[3], torch.tensor([0.132, 0.0, -0.896]), atol=1e-6)  # r_ankle
    # +90 deg about x takes the body's up (+Z) to the camera's -y: the head is up in the image
    root = torch.tensor([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])[None, None, None]
    j = Flex.fk(local, root, bones)[0, 0, 0]
    assert j[10, 1] == pytest.approx(-(0.233 + 0.257 + 0.121 + 0.115), abs=1e-6)


MIXING = FlexConfig(width=32, heads=4, view_mixing=True, fusion_blocks=2)


def _with_random_mixing(m: Flex) -> Flex:
    """Mixing convolutions and added blocks start at zero (the identity); give them weights."""
    g = torch.Generator().manual_seed(5)
    for name, prm in m.named_parameters():
        if is_grown_layer(name):
            prm.data = 0.1 * torch.randn(prm.shape, generator=g)
    return m


@pytest.mark.parametrize("cfg", [FlexConfig(width=32, heads=4), MIXING], ids=["late fusion", "view mixing"])
def test_output_does_not_depend_on_view_order(cfg):
    m = _with_random_mixing(Flex(cfg)).eval()
    x, ls, vm = _inputs()
    vm[0, 1, 5:9] = False  # a view missing for some frames
    perm = torch.tensor([2, 0, 1])
    with torch.no_grad():
        a, b = m(x, ls, vm), m(x[:, perm], ls[:, perm], vm[:, perm])
    assert (a.local_quats - b.local_quats).abs().max() < 1e-5
    assert (a.bones - b.bones).abs().max() < 1e-5
    assert (a.joints3d[:, perm] - b.joints3d).abs().max() < 1e-5  # per-view outputs follow their view


def test_view_mixing_lets_one_views_features_see_the_others():
    """Early fusion: with view mixing, view 0's per-view features (before the attention)
    change when only view 1's 2D changes; without it they cannot (late fusion). An absent
    view's input must not reach the others."""
    x, ls, vm = _inputs()
    x2 = x.clone()
    x2[:, 1] += 1.0
    for cfg, coupled in ((FlexConfig(width=32, heads=4), False), (MIXING, True)):
        m = _with_random_mixing(Flex(cfg)).eval()
        feats = lambda xx: torch.cat([xx.reshape(B, K, T, 51), ls[..., None]], -1).permute(0, 1, 3, 2)
        with torch.no_grad():
            _, a = m.F_Q(feats(x), vm)
            _, b = m.F_Q(feats(x2), vm)
            vm_absent = vm.clone()
            vm_absent[:, 1] = False
            _, c = m.F_Q(feats(x), vm_absent)
            _, d = m.F_Q(feats(x2), vm_absent)
        moved = float((a[:, 0] - b[:, 0]).abs().max())
        assert (moved > 1e-3) == coupled, (cfg, moved)
        assert float((c[:, 0] - d[:, 0]).abs().max()) < 1e-6  # a masked view's values never leak


def test_added_layers_start_as_the_identity_so_trained_weights_carry_over(tmp_path):
    """flex.train --init-from: a late-fusion model's weights loaded into a view-mixing model
    with an extra fusion block give the same output (the new layers start at zero), and a
    file of another width is refused with one line."""
    from flex.step import export_weights, init_from
    from flex.weights import WeightsError
    base = Flex(FlexConfig(width=32, heads=4)).eval()
    with torch.no_grad():  # non-trivial normalisation statistics, as trained weights have
        for mod in base.modules():
            if isinstance(mod, torch.nn.BatchNorm1d):
                mod.running_mean.uniform_(-0.5, 0.5)
                mod.running_var.uniform_(0.5, 2.0)
    f = tmp_path / "base.pt"
    export_weights(f, base, base.cfg, {})
    grown = Flex(MIXING)
    init_from(grown, JointDiscriminators(MIXING), f)
    grown.eval()
    x, ls, vm = _inputs()
    vm[1, 2, :10] = False
    same = Flex(FlexConfig(width=32, heads=4))  # the exported (fp16) weights, as they are
    init_from(same, JointDiscriminators(MIXING), f)
    with torch.no_grad():
        a, b = same.eval()(x, ls, vm), grown(x, ls, vm)
        assert float((a.joints3d - b.joints3d).abs().max()) < 1e-5
        assert float((a.bones - b.bones).abs().max()) < 1e-6
    with pytest.raises(WeightsError, match="does not fit this network"):
        init_from(Flex(FlexConfig(width=48, heads=4)), JointDiscriminators(MIXING), f)


def test_any_number_of_views_and_length():
    m = Flex(FlexConfig(width=32, heads=4)).eval()
    for k, t in ((1, 13), (8, 40)):
        x, ls, vm = _inputs(1, k, t)
        with torch.no_grad():
            out = m(x, ls, vm)
        assert out.joints3d.shape == (1, k, t, 17, 3) and out.bones.shape == (1, 10)


def _fake_batch(b=B, k=K, t=T):
    g = torch.Generator().manual_seed(2)
    rot = torch.tensor(quat_identity((b, t, N_RIG)), dtype=torch.float32)
    rot[:, :, list(PRED_JOINTS)] += 0.1 * torch.randn(b, t, len(PRED_JOINTS), 4, generator=g)
    rot = rot / rot.norm(dim=-1, keepdim=True)
    return {"joints_subj": 0.3 * torch.randn(b, k, t, 17, 3, generator=g), "bones": torch.full((b, 10), 0.25),
            "R_subj": torch.eye(3).expand(b, k, t, 3, 3),
            "log_zf": torch.full((b, k, t), -5.0), "contact": (torch.rand(b, t, 2, generator=g) > 0.5).float(),
            "root_cam": torch.randn(b, k, t, 3, generator=g), "rotations": rot}


def test_gradients_reach_every_head_including_through_the_gan_term():
    m, d = Flex(FlexConfig(width=32, heads=4)), JointDiscriminators(FlexConfig(width=32))
    x, ls, vm = _inputs()
    out = m(x, ls, vm)
    terms = generator_losses(out, _fake_batch(), vm, torch.zeros(B, K), d, LossWeights())
    terms["total"].backward()
    for name in ("F_Q.expand.weight", "E_Q.out.weight", "E_root.out.weight", "F_S.expand.weight",
                 "E_S_out.weight", "F_Q.fusion_token"):
        g = dict(m.named_parameters())[name].grad
        assert g is not None and g.abs().sum() > 0, name
    # the adversarial term alone trains the rotation head (the release detached it: zero)
    m.zero_grad()
    out = m(x, ls, vm)
    ((d(out.local_quats) - 1) ** 2).mean().backward()
    assert m.E_Q.out.weight.grad.abs().sum() > 0
    # and the discriminator gets gradients from its own loss
    d.zero_grad()
    discriminator_loss(d, _fake_batch()["rotations"], out.local_quats).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in d.parameters())


def test_short_training_run_lowers_the_loss():
    """40 Adam steps on one fixed batch of real generator data: L_P (dm) must fall by >= 30%."""
    from flex.step import forward_batch, to_torch
    from flex.data import generate, sample_window
    ps = generate("boxing", 3, 64, 3)
    rng = np.random.default_rng(0)
    batch = to_torch({k: np.stack([sample_window(ps, rng, 32, 3, detector="gt")[k] for _ in range(4)]) for k in
                      sample_window(ps, rng, 32, 3, detector="gt")})
    m, d = Flex(FlexConfig(width=48, heads=4)), JointDiscriminators(FlexConfig(width=48))
    opt = torch.optim.Adam(m.parameters(), lr=2e-3)
    losses = []
    for _ in range(40):
        out, nv = forward_batch(m, batch)
        terms = generator_losses(out, batch, nv["view_mask"], nv["log_scale"], d, LossWeights())
        opt.zero_grad()
        terms["total"].backward()
        opt.step()
        losses.append(float(terms["P"].detach()))
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5])


def test_bf16_autocast_keeps_rotations_fk_and_outputs_fp32_and_moves_the_joints_by_about_a_millimetre():
    """flex.train --bf16: the shipped weights on a real 4-view window, fp32 against the
    bfloat16 autocast of forward_batch. Every output stays float32 (the rotations and FK run
    outside the autocast: bf16 there would return bfloat16 joints and lose ~1% over the
    kinematic chain), the fp32 path is bit-identical to a plain call, and the joints move by
    a mean of 1-2 mm (measured 1.4 mm in benchmarks/train_step_speed.py; bound 5 mm, while
    bf16's 8-bit mantissa through a wrong cast or the FK would move them by centimetres)."""
    from flex.data import generate, sample_window
    from flex.step import forward_batch, to_torch
    model = load().model
    ps = generate("boxing", 20003, 64, 4)
    rng = np.random.default_rng(0)
    b = to_torch({k: v[None] for k, v in sample_window(ps, rng, 48, 4, detector="sim").items()})
    with torch.no_grad():
        ref, nv = forward_batch(model, b)
        again, _ = forward_batch(model, b, bf16=False)
        low, _ = forward_batch(model, b, bf16=True)
    for name in ("local_quats", "root_rot", "log_depth", "contact_logits", "bones", "joints3d"):
        assert getattr(low, name).dtype == torch.float32, name
        assert torch.equal(getattr(again, name), getattr(ref, name)), name
    gap_mm = ((low.joints3d - ref.joints3d).norm(dim=-1)[nv["view_mask"]] * 1000).mean()
    assert 0.0 < gap_mm < 5.0
    assert (low.bones - ref.bones).abs().max() < 0.01  # metres: one skeleton either way


def test_bf16_training_step_updates_the_same_layers_as_fp32_with_finite_gradients():
    """A flex.step.train_step under bf16 on generator data (early-fusion network, its mixing
    layers and an extra fusion block included): the loss is finite, the weights stay fp32,
    and exactly the parameters an fp32 step moves are moved -- all but the convolutions of
    the extra block, whose zeroed normalisation (it starts as the identity) gives them no
    gradient in a first step, in either precision."""
    from flex.data import generate, sample_window
    from flex.step import to_torch, train_step
    ps = generate("dance", 3, 64, 3)
    rng = np.random.default_rng(0)
    items = [sample_window(ps, rng, 32, 3, detector="sim") for _ in range(4)]
    b = to_torch({k: np.stack([it[k] for it in items]) for k in items[0]})
    cfg = FlexConfig(width=32, heads=4, view_mixing=True, fusion_blocks=2)
    moved = {}
    for bf16 in (False, True):
        torch.manual_seed(0)
        m, d = Flex(cfg), JointDiscriminators(cfg)
        before = {k: v.detach().clone() for k, v in m.named_parameters()}
        opt_g, opt_d = torch.optim.Adam(m.parameters(), lr=1e-3), torch.optim.Adam(d.parameters(), lr=1e-3)
        terms, loss_d = train_step(m, d, opt_g, opt_d, b, LossWeights(), bf16=bf16)
        assert torch.isfinite(terms["total"]) and torch.isfinite(loss_d)
        assert all(v.dtype == torch.float32 for v in m.parameters())
        moved[bf16] = {k for k, v in m.named_parameters() if not torch.equal(v.detach(), before[k])}
    assert moved[True] == moved[False]
    still = {k for k, _ in Flex(cfg).named_parameters()} - moved[True]
    import re
    conv_of_extra = re.compile(r"\.extra\.\d+\.(branches\.\d+\.0|mix\.\d+)\.(weight|bias)$")
    assert still and all(conv_of_extra.search(k) for k in still), sorted(still)


def test_reconstruct_validates_input():
    r = FlexReconstructor(Flex(FlexConfig(width=32, heads=4)))
    good = np.random.default_rng(0).uniform(100, 300, size=(2, 20, 17, 3)).astype(np.float32)
    good[..., 2] = 1.0
    with pytest.raises(ValueError, match=r"\(K, T, 17, 3\)"):
        r.reconstruct(good[..., :2])
    with pytest.raises(ValueError, match="1 to 8 views, got K = 0"):
        r.reconstruct(good[:0])
    with pytest.raises(ValueError, match=f"at least {RECEPTIVE_FIELD}"):
        r.reconstruct(good[:, :5])
    nan = good.copy()
    nan[0, 3, 7, :2] = np.nan  # a missing joint: treated as confidence 0, no NaN in the output
    out = r.reconstruct(nan)
    assert np.isfinite(out.joints3d).all() and out.joints3d.shape == (2, 20, 17, 3)


def test_bundled_weights_reconstruct_a_held_out_sequence():
    """flex.load() works offline with assets/flex_default.pt and reconstructs a held-out
    synthetic sequence (seed 20002, never used in training; exact 2D, 4 moving views):
    MPJPE (paper rescale, subject-centred frames) below BUNDLED_BOUND_MM, and below
    BUNDLED_FIT_BOUND_MM with the multi-view 2D fit; see the model card for how it was measured."""
    from geometry import metrics as M
    from flex.data import generate, sample_window
    model = load()
    ps = generate("dance", 20002, 64, 4)
    item = sample_window(ps, np.random.default_rng(0), 64, 4, detector="gt", subject=0, start=0, views=[0, 1, 2, 3])
    out = model.reconstruct(item["kp"])
    err = M.mpjpe(out.joints3d, item["joints_subj"].astype(float))
    assert err < BUNDLED_BOUND_MM
    assert 0.1 < out.bones[1] < 0.7  # a human thigh, metres: metric size comes from the 2D alone
    fitted = model.reconstruct(item["kp"], refine=True)
    assert fitted.refined and M.mpjpe(fitted.joints3d, item["joints_subj"].astype(float)) < BUNDLED_FIT_BOUND_MM
    assert fitted.bones.mean() == pytest.approx(out.bones.mean(), rel=0.05)  # the fit keeps the network's size


def test_training_pool_rig_knobs():
    """--rig-knobs: about half the pool sequences (seeded by scene and seed) get a rig with
    occlusion knobs; the others, and every sequence without the flag, keep the plain rig
    byte for byte (the benchmark's held-out set is generated without knobs)."""
    from flex.data import generate
    changed = 0
    for seed in range(8):
        plain = generate("boxing", seed, 20, 3)
        knobs = generate("boxing", seed, 20, 3, rig_knobs=True)
        assert generate("boxing", seed, 20, 3, rig_knobs=True).R.tobytes() == knobs.R.tobytes()
        np.testing.assert_array_equal(plain.joints3d, knobs.joints3d)  # the motion never changes
        changed += plain.R.tobytes() != knobs.R.tobytes()
    assert 2 <= changed <= 6, changed
