"""FLEX multi-view motion reconstruction (our PyTorch implementation).

    import flex
    model = flex.load()                 # bundled weights in assets/flex_default.pt
    out = model.reconstruct(kp2d)       # kp2d (K, T, 17, 3): pixel x, y, confidence
"""
from .api import FlexOutput, FlexReconstructor, load  # noqa: F401
