"""Seed namespaces: the training pool cannot draw a sequence a user, validation or test seed names."""
from __future__ import annotations

import pytest

from synth import seeds


def test_namespaces_are_disjoint():
    assert seeds.namespace(0) == "user" and seeds.namespace(20_000) == "validation"
    assert seeds.namespace(30_000) == "test" and seeds.namespace(seeds.train_seed(0)) == "train"
    assert seeds.train_seed(0) >= seeds.USER_SEED_LIMIT
    assert set(seeds.CALIBRATION) <= set(seeds.VALIDATION)
    assert not set(seeds.VALIDATION) & set(seeds.TEST)


def test_user_seeds_are_checked():
    assert seeds.check_user_seed(30_000) == 30_000
    for bad in (-1, seeds.USER_SEED_LIMIT, seeds.train_seed(5)):
        with pytest.raises(ValueError, match="seed must be in 0..2147483647"):
            seeds.check_user_seed(bad)


def test_training_pool_draws_from_the_training_namespace():
    from flex.data import Pool
    pool = Pool(3, 48, seed=0, n_cams=2, progress=False)
    names = [ps.name.split("+")[0] for ps in pool.items]  # "<scene>_s<seed>"
    assert all(seeds.namespace(int(n.rsplit("_s", 1)[1])) == "train" for n in names), names


def test_cli_refuses_training_seeds(tmp_path):
    from synth.render import main
    assert main(["--labels-only", "--seed", str(seeds.train_seed(0)), "--out", str(tmp_path)]) != 0
    assert not any(tmp_path.iterdir())
