"""The exchange search: rank-r updates equal fresh inverses, and no single exchange improves the result."""
import math

import numpy as np
import pytest

from gcal.planning import plan as P
from gcal.errors import GcalInputError
from gcal.model.robot import TABLE_1
from tests.conftest import PLAN_SPECS as SPECS, plan_information as _info


def test_rank_r_updates_equal_a_fresh_inverse_and_scans_equal_direct_evaluation():
    _, info = _info(TABLE_1, SPECS["locked"], 200, seed=1)
    rng = np.random.default_rng(0)
    rows = rng.choice(200, 40, replace=False)
    for criterion in P.CRITERIA:
        design = P.Design(info, criterion)
        design.reset(design.information(rows[:30]))
        design.chosen[rows[:30]] = True
        design.members = list(rows[:30])
        for k in rows[30:36]:
            design.update(int(k), 1)
        for k in rows[:4]:
            design.update(int(k), -1)
        M = design.information()
        np.testing.assert_allclose(design.M, M, rtol=1e-9, atol=1e-9 * np.abs(M).max())
        C = np.linalg.inv(M)
        np.testing.assert_allclose(design.C[:info.b, :info.b], C[:info.b, :info.b], rtol=1e-6,
                                   atol=1e-9 * np.abs(C[:info.b, :info.b]).max())
        FC = info.F @ C
        if criterion != "d":                       # D-optimality keeps only F_k C F_kᵀ
            np.testing.assert_allclose(design.G, FC, rtol=1e-6, atol=1e-8 * np.abs(FC).max())
        FCF = np.einsum("kap,kcp->kac", FC, info.F)
        np.testing.assert_allclose(design.Q, FCF, rtol=1e-6, atol=1e-8 * np.abs(FCF).max())
        members = np.flatnonzero(design.chosen)
        if criterion == "d":                       # an exchange scored without moving
            k, cand = members[3], np.flatnonzero(~design.chosen)[:8]
            for j, loss in zip(cand, design.exchange_losses_d(k, cand)):
                direct = _loss("d", P.geometry_covariance(info, np.r_[np.setdiff1d(members, [k]), j]), info)
                assert loss == pytest.approx(direct, rel=1e-7), (k, j)
        for sign, cand in ((1, np.flatnonzero(~design.chosen)[:8]), (-1, members[:8])):
            losses = design.scan(cand, sign)
            for k, loss in zip(cand, losses):
                new = np.setdiff1d(members, [k]) if sign < 0 else np.r_[members, k]
                cov = P.geometry_covariance(info, new)
                direct = _loss(criterion, cov, info)
                # The spectral criteria score only their shortlist (inf elsewhere); the smallest
                # eigenvalues of C carry the round-off of the updates, hence their looser tolerance.
                if np.isfinite(loss):
                    rel = 1e-7 if criterion in ("d", "a", "max-std") else 1e-5
                    assert loss == pytest.approx(direct, rel=rel, abs=1e-12), (criterion, sign, k)


def _loss(criterion, cov, info):
    idx = P.indices_of(cov, info.position_weight)
    if criterion == "d":
        return -math.log(idx["d"])
    if criterion in ("a", "max-std", "i"):
        return idx[criterion]
    return -idx[criterion]


@pytest.mark.parametrize("criterion", ["d", "max-std", "e", "i"])
def test_no_single_exchange_improves_the_final_design(criterion):
    _, info = _info(TABLE_1, SPECS["position"], 150, seed=3)
    search = P.optimise(info, 20, criterion)
    assert len(set(search.rows.tolist())) == 20
    best = _loss(criterion, P.geometry_covariance(info, search.rows), info)
    assert best == pytest.approx(search.loss, rel=1e-9)
    outside = np.setdiff1d(np.arange(150), search.rows)
    for i in range(20):
        for j in outside:
            trial = search.rows.copy()
            trial[i] = j
            cov = P.geometry_covariance(info, trial)
            if cov is not None:
                assert _loss(criterion, cov, info) >= best - 1e-9 * abs(best), (i, j)


def test_too_few_configurations_is_bad_input():
    _, info = _info(TABLE_1, SPECS["position"], 100)
    with pytest.raises(GcalInputError, match="identify"):
        P.optimise(info, 5, "d")
    with pytest.raises(GcalInputError, match="criterion"):
        P.optimise(info, 30, "f")
