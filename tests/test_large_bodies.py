"""Bodies larger than 3x3 (EvoGym's design spaces are 5x5 and larger): validation and viability
per body, and parity with EvoGym 2.0.0's Walker-v0 for 4x4, 5x5, 3x5, 5x3 and 7x7 bodies, among
them bodies with more points than a filled grid (voxels that touch only at a corner keep two
points), open loop, 100 env steps (tests/data/evogym_large_bodies_openloop.npz: random viable
bodies, random actions in [0.6, 1.6], recorded with EvoGym built by build_evogym.sh)."""

import numpy as np
import pytest

from conftest import DATA, open_loop_against_evogym
from voxtaichi.bodies import batch_capacity, compile_bodies, grid_capacity
from voxtaichi.morphology import InvalidBodyError, is_viable, morphology_id, validate_body

TOLERANCE = 1e-9


@pytest.fixture(scope="module")
def recorded():
    d = np.load(DATA / "evogym_large_bodies_openloop.npz")
    by_shape = {}
    for k in range(int(d["n"])):
        by_shape.setdefault(d[f"b{k}_body"].shape, []).append(k)
    return d, by_shape


def test_the_recordings_hold_every_size_and_bodies_beyond_a_filled_grids_points(recorded):
    d, by_shape = recorded
    assert set(by_shape) == {(4, 4), (5, 5), (3, 5), (5, 3), (7, 7)}
    beyond = [k for ks in by_shape.values() for k in ks
              if d[f"b{k}_positions"].shape[2] > grid_capacity(d[f"b{k}_body"].shape)[0]]
    assert len(beyond) == 3                       # one each of 4x4, 5x5 and 7x7


@pytest.mark.parametrize("shape", [(4, 4), (5, 5), (3, 5), (5, 3), (7, 7)], ids=lambda s: f"{s[0]}x{s[1]}")
def test_larger_bodies_follow_evogym(recorded, shape):
    d, by_shape = recorded
    ks = by_shape[shape]
    bodies = np.stack([d[f"b{k}_body"] for k in ks])
    batch = compile_bodies(bodies)
    assert batch_capacity(batch)[0] == max(grid_capacity(shape)[0], int(batch.n_points.max()))
    pairs = open_loop_against_evogym(d, "b", ks)            # one batch: one simulator
    for i, (k, (got, ref)) in enumerate(zip(ks, pairs)):
        assert ref.shape[1] == batch.n_points[i]           # EvoGym's points, one for one
        assert np.array_equal(got[0], ref[0])
        assert np.abs(got - ref).max() <= TOLERANCE, (k, np.abs(got - ref).max())


def test_viability_and_ids_of_larger_bodies():
    ring = np.full((6, 6), 3)
    ring[1:5, 1:5] = 0
    assert is_viable(ring) and validate_body(ring).shape == (6, 6)
    split = ring.copy()
    split[0, :] = 0
    split[:, 0] = 0
    split[5, 3] = 0
    assert not is_viable(split)                   # two groups: flood fill per body beyond 12 cells
    assert is_viable(np.stack([ring, split])).tolist() == [True, False]
    five = np.full((5, 5), 4)
    assert morphology_id(five) == int("4" * 25, 5)           # 25 cells: ids still fit int64
    with pytest.raises(InvalidBodyError, match="at most 25 cells"):
        morphology_id(ring)
    with pytest.raises(InvalidBodyError, match=r"1<=R,C<=10"):
        validate_body(np.full((11, 2), 3))


def test_bodies_are_sampled_as_evogyms_sample_robot_draws_them():
    from voxtaichi.morphology import EVOGYM_SAMPLE_ODDS, sample_bodies

    a = sample_bodies((5, 5), 400, np.random.default_rng(3), min_actuators=1)
    b = sample_bodies((5, 5), 400, np.random.default_rng(3), min_actuators=1)
    assert a.shape == (400, 5, 5) and np.array_equal(a, b)                 # the generator alone
    assert is_viable(a, min_actuators=1).all() and not np.array_equal(a[0], a[1])
    share = np.bincount(a.reshape(-1), minlength=5) / a.size
    # the four materials equally often, empty cells rarer than EvoGym's 3 in 7 draws (bodies
    # with holes that split them are drawn again)
    assert np.ptp(share[1:]) < 0.02 and 0.25 < share[0] < 3 / 7
    assert EVOGYM_SAMPLE_ODDS == (0.6, 0.2, 0.2, 0.2, 0.2)
    paper = sample_bodies((4, 4), 50, np.random.default_rng(1))
    assert (np.isin(paper, (3, 4)).sum(axis=(1, 2)) >= 3).all()
    with pytest.raises(ValueError, match="no viable 1x2 body"):
        sample_bodies((1, 2), 1, np.random.default_rng(0))
