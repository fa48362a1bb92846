"""benchmarks/error_anatomy.py: the rearrangements of a detector's error
(benchmarks.detector_error) are what they claim."""
import numpy as np
import pytest

from benchmarks.detector_error import VARIANTS, rearrange, series_means


def _errors(seed=0, S=2, C=3, T=40, J=17):
    """A per-series mean (std 0.05) plus residual noise (std 0.02), 10% missed, one series
    missed throughout."""
    rng = np.random.default_rng(seed)
    err = rng.normal(0, 0.05, (S, C, 1, J, 2)) + rng.normal(0, 0.02, (S, C, T, J, 2))
    err[rng.random((S, C, T, J)) < 0.1] = np.nan
    err[1, 2, :, 4] = np.nan
    conf = np.where(np.isfinite(err).all(-1), rng.uniform(0.5, 1, (S, C, T, J)), 0.0)
    return err, conf


def test_rearrangements_split_the_error_into_its_series_means_and_the_rest():
    """no-mean has zero series means and mean-only zero residual, their sum is the error;
    mean-clip caps each mean's length at the clip (0.03) and leaves shorter ones and the
    residual; mean-sign keeps every mean's length and flips about half of them; shift moves
    every view by T/2 with its confidences; missed stays missed in every variant."""
    err, conf = _errors()
    m = series_means(err)
    rng = np.random.default_rng(1)
    out = {v: rearrange(err, conf, v, rng, clip=0.03) for v in VARIANTS}
    miss = ~np.isfinite(err).all(-1)
    for v in ("as-is", "no-mean", "mean-only", "mean-clip", "mean-sign"):
        assert np.array_equal(~np.isfinite(out[v][0]).all(-1), miss), v
        np.testing.assert_array_equal(out[v][1], conf)
    np.testing.assert_allclose(series_means(out["no-mean"][0]), 0.0, atol=1e-12)
    mo = out["mean-only"][0]
    np.testing.assert_allclose(np.where(miss[..., None], 0, mo - m), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.nan_to_num(out["no-mean"][0] + mo - err), 0.0, atol=1e-12)
    mc = series_means(out["mean-clip"][0])
    n_in, n_out = np.linalg.norm(m, axis=-1), np.linalg.norm(mc, axis=-1)
    assert (n_in > 0.03).mean() > 0.3                                   # the case is exercised
    np.testing.assert_allclose(n_out, np.minimum(n_in, 0.03), atol=1e-12)
    ms = series_means(out["mean-sign"][0])
    np.testing.assert_allclose(np.linalg.norm(ms, axis=-1), n_in, atol=1e-12)
    flipped = (np.sum(ms * m, axis=-1) < 0)[n_in > 0]
    assert 0.35 < flipped.mean() < 0.65, flipped.mean()
    T = err.shape[2]
    np.testing.assert_array_equal(out["shift"][0][:, :, T // 2:], err[:, :, :T - T // 2])
    np.testing.assert_array_equal(out["shift"][1][:, :, T // 2:], conf[:, :, :T - T // 2])
    assert np.all(series_means(err)[1, 2, :, 4] == 0.0)                # no detection: mean 0, not NaN
    with pytest.raises(ValueError, match="unknown variant 'nope'"):
        rearrange(err, conf, "nope", rng)
