"""Candidate configurations: sampled lock sets, the poses the true robot reaches, the visiting order."""
import numpy as np
import pytest

from gcal.planning import plan as P
from gcal.errors import GcalInputError
from gcal.model.kinematics import readings
from gcal.model.robot import TABLE_1
from tests.conftest import PLAN_SPECS as SPECS


def test_visiting_order_is_a_permutation_and_2_opt_only_shortens_the_path():
    rng = np.random.default_rng(4)
    q = rng.uniform(0, 0.3, (40, 6))
    path = P.short_path(q, q.mean(axis=0))
    assert sorted(path.tolist()) == list(range(40))
    length = np.sum(np.linalg.norm(np.diff(q[path], axis=0), axis=1))
    # nearest neighbour alone, from the same start
    order, left = [path[0]], set(range(40)) - {path[0]}
    while left:
        nxt = min(left, key=lambda j: np.linalg.norm(q[order[-1]] - q[j]))
        order.append(nxt)
        left.remove(nxt)
    assert length <= np.sum(np.linalg.norm(np.diff(q[order], axis=0), axis=1)) + 1e-12


def test_sampled_lock_sets_split_the_pool_evenly_and_keep_their_joint_locked():
    candidates = P.sample_candidates(TABLE_1, SPECS["locked"], 41, np.random.default_rng(2))
    sets = candidates.lock_sets()
    assert [(kind, leg) for kind, leg, _ in sets.values()] == [("U", 1), ("S", 4)]
    assert sorted(len(rows) for _, _, rows in sets.values()) == [20, 21]
    P._check_lock_sets("candidates", TABLE_1, candidates)           # locked on the nominal robot
    with pytest.raises(GcalInputError, match="--pool must be at least 4"):
        P.sample_candidates(TABLE_1, SPECS["locked"], 3, np.random.default_rng(2))


def test_on_the_nominal_robot_the_commanded_poses_are_the_targets():
    for spec in (SPECS["position"], SPECS["locked"]):
        candidates = P.sample_candidates(TABLE_1, spec, 30, np.random.default_rng(3))
        q = readings(candidates.world_R_ee, candidates.world_t_ee, TABLE_1)
        R, t = P.commanded_poses(TABLE_1, TABLE_1, candidates, q)
        np.testing.assert_allclose(R, candidates.world_R_ee, atol=1e-9)
        np.testing.assert_allclose(t, candidates.world_t_ee, atol=1e-9)


def test_the_visiting_order_visits_each_lock_set_in_turn():
    candidates = P.sample_candidates(TABLE_1, SPECS["locked"], 40, np.random.default_rng(5))
    rows = np.arange(0, 40, 2)
    order = P.visiting_order(TABLE_1, candidates, rows)
    assert sorted(order.tolist()) == rows.tolist()
    sets = candidates.lock_set[order]
    assert np.all(np.diff(sets) >= 0)                                # one set after the other
