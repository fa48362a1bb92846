"""The bounds of a generation request, in one place: ``synth.generate.RenderConfig``
(hence ``python -m synth.render``), the ``synth.dataset`` spec checks and the camera rig
(``synth.cameras.make_rig``) all take them from here."""

#: number of cameras of a rig
MIN_CAMS, MAX_CAMS = 1, 16
#: sequence length in frames (the upper bound: a typo such as 1e8 would run for days)
MIN_FRAMES, MAX_FRAMES = 2, 100_000
#: frames per second
MIN_FPS, MAX_FPS = 1.0, 240.0
#: each side of the image, in pixels
MIN_RES_PX, MAX_RES_PX = 16, 8192
