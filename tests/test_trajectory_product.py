"""sled.trajectory._product, the numpy product of rotation stacks that build_trajectory uses: the
same bits as scipy's Rotation.__mul__ (so the exact trajectory, and every file made from it, is
unchanged), on random stacks and on the trajectory itself."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hdtsim.sled.trajectory import _product


@pytest.mark.parametrize("seed", range(40))
def test_product_is_scipys_to_the_last_bit(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 3000))
    p = Rotation.random(n, random_state=seed)
    kinds = [Rotation.random(n, random_state=seed + 1000),  # any rotations
             Rotation.from_rotvec(rng.normal(0.0, 1e-5, (n, 3))),  # vibration-sized
             Rotation.from_rotvec(np.column_stack([np.zeros(n), rng.normal(0, 1e-3, n), np.zeros(n)])),  # yaw only
             Rotation.from_quat(np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))),  # identity
             p.inv()]  # the product is the identity up to rounding
    for q in kinds:
        ours, theirs = _product(p, q).as_quat(), (p * q).as_quat()
        assert ours.dtype == theirs.dtype and np.array_equal(ours, theirs)


def test_product_of_other_shapes_is_scipys():
    p, q = Rotation.random(5, random_state=1), Rotation.random(random_state=2)
    assert np.array_equal(_product(p, q).as_quat(), (p * q).as_quat())  # a single rotation: scipy's own
    assert np.array_equal(_product(q, q).as_quat(), (q * q).as_quat())


def test_the_trajectory_is_the_one_scipys_product_builds(small_run, small_scenario, monkeypatch):
    import hdtsim.sled.trajectory as T
    from hdtsim.core.seeds import stream

    truth = small_run[1].truth
    ours = T.build_trajectory(small_scenario.sled, truth, stream(5, "sled.trajectory"))
    monkeypatch.setattr(T, "_product", lambda p, q: p * q)
    theirs = T.build_trajectory(small_scenario.sled, truth, stream(5, "sled.trajectory"))
    assert np.array_equal(ours._rot.rotations.as_quat(), theirs._rot.rotations.as_quat())
    assert np.array_equal(ours._rot.interpolator.c, theirs._rot.interpolator.c)
    assert np.array_equal(ours._pos.c, theirs._pos.c)
    t = np.linspace(ours.t_start_s, ours.t_end_s, 1001)
    assert np.array_equal(ours.rotation(t).as_quat(), theirs.rotation(t).as_quat())
    assert np.array_equal(ours.position_m(t), theirs.position_m(t))
