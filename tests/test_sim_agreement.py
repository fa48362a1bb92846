"""benchmarks/sim_agreement.py: the profile variants it derives and the agreement it reports
(benchmarks.detector_error)."""
import numpy as np
import pytest

from benchmarks import detector_error as DE
from synth.detector_sim import detector_profile


def test_variant_multiplies_every_value_of_a_field_and_sets_scalars():
    """shared_3d_m*5 scales all 17 per-keypoint values (the calibrated profile stores 17);
    temporal_sigma_frames=2 replaces the scalar; the other fields stay the calibrated ones."""
    base = detector_profile("calibrated")
    name, prof = DE.parse_variant("v=shared_3d_m*5,temporal_sigma_frames=2", base)
    assert name == "v"
    np.testing.assert_allclose(prof.shared_3d_m, 5 * np.asarray(base.shared_3d_m))
    assert prof.temporal_sigma_frames == 2.0 and prof.jitter_visible == base.jitter_visible


@pytest.mark.parametrize("text, message", [
    ("v=nonsense*2", "unknown profile field 'nonsense'"),
    ("v=jitter_bias*x", "'x' is not a number"),
    ("jitter_bias", "expected NAME=FIELD"),
])
def test_bad_variant_is_one_clear_error(text, message):
    with pytest.raises(ValueError, match=message):
        DE.parse_variant(text, detector_profile("calibrated"))


def test_summary_is_the_median_relative_deviation():
    """FLEX ratios 1.1, 0.5, 1.2 -> deviations 0.1, 0.5, 0.2: median 0.2, one within 15%;
    fit ratios all 1 -> median 0, three within."""
    per = {"mediapipe": {"a": (10.0, 10.0), "b": (10.0, 20.0), "c": (10.0, 5.0)},
           "sim": {"a": (11.0, 10.0), "b": (5.0, 20.0), "c": (12.0, 5.0)}}
    s = DE.summary(per, "sim")
    assert s["median_dev"] == pytest.approx([0.2, 0.0]) and s["within_15pct"] == [1, 3] and s["n"] == 3
