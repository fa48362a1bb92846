"""Per-view 2D normalisation that needs no intrinsics.

Each view is centred on its 2D pelvis in every frame and divided by one scale per view
(the median over frames of the confidence-weighted RMS distance of the joints from the
pelvis, in pixels). The per-frame size relative to that scale is kept as a feature
(``log_size``), so the network still sees a person approach or recede.

Depth: a body of metric size L at depth z appears f L / z pixels large, so the scale-free
quantity ``log(z * s / f)`` (s = the view's pixel scale) depends on the body, not on the
camera. The network predicts it; ``log(z / f) = prediction - log(s)`` recovers the root
depth in focal-length units.
"""
from __future__ import annotations

import torch

from geometry.detections import MIN_JOINTS

PELVIS, R_HIP, L_HIP = 0, 1, 4
MIN_CONF = 1e-3


def normalize_views(kp):
    """kp (..., K, T, 17, 3) pixels + confidence (torch) -> dict with
    x (..., K, T, 17, 3) normalised coordinates (+ confidence, 0 where missing),
    log_size (..., K, T), view_mask (..., K, T) bool (a view has >= 4 joints that frame),
    log_scale (..., K) log pixel scale s of each view, centre (..., K, T, 2) pixel pelvis."""
    xy, conf = kp[..., :2], kp[..., 2]
    ok = (conf > MIN_CONF) & torch.isfinite(xy).all(-1)
    conf = torch.where(ok, conf, torch.zeros_like(conf))
    xy = torch.where(ok[..., None], xy, torch.zeros_like(xy))
    # pelvis; fall back to the hip midpoint when the pelvis itself is missing
    hips_ok = ok[..., R_HIP] & ok[..., L_HIP]
    hip_mid = 0.5 * (xy[..., R_HIP, :] + xy[..., L_HIP, :])
    centre = torch.where(ok[..., PELVIS, None], xy[..., PELVIS, :], hip_mid)
    centre_ok = ok[..., PELVIS] | hips_ok
    # where neither exists use the confidence-weighted mean of the joints
    w = conf / conf.sum(-1, keepdim=True).clamp_min(MIN_CONF)
    mean_xy = (xy * w[..., None]).sum(-2)
    centre = torch.where(centre_ok[..., None], centre, mean_xy)
    rel = xy - centre[..., None, :]
    size = torch.sqrt(((rel ** 2).sum(-1) * w).sum(-1)).clamp_min(1e-3)  # (..., K, T)
    view_mask = ok.sum(-1) >= MIN_JOINTS  # geometry.detections: a detected person
    big = torch.full_like(size, float("nan"))
    s = torch.nanmedian(torch.where(view_mask, size, big), dim=-1).values  # (..., K)
    s = torch.where(torch.isfinite(s), s, torch.ones_like(s))
    x = rel / s[..., None, None, None]
    x = torch.where(ok[..., None], x, torch.zeros_like(x))
    log_size = torch.where(view_mask, torch.log(size / s[..., None]), torch.zeros_like(size))
    out = torch.cat([x, conf[..., None]], dim=-1)
    return {"x": out, "log_size": log_size, "view_mask": view_mask, "log_scale": torch.log(s), "centre": centre}
