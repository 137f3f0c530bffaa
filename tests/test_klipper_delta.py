"""Klipper's reduced delta model: towers, abs endstops, trilateration, stable positions, Jacobians."""
import math

import numpy as np
import pytest

from gcal.model.klipper_delta import (BASIC, EXTENDED, KlipperDelta, Unreachable, analyze_distances,
                                      analyze_stable_pairs, object_points)
from tests.klipper_printer import NOMINAL, SAVED, STABLE, STEP

EPS = np.finfo(float).eps


def klipper_formulas(radius, angles, arms, endstops, step, stable):
    """The nozzle from Klipper's formulas, re-derived here one point at a time with math only.

    Towers ``(r cos a, r sin a)``; carriage heights ``position_endstop + √(arm² − r²) − steps·step``;
    the nozzle is the lower intersection of the three spheres, found in the frame whose x axis runs
    from sphere 1 to sphere 2 and whose y axis lies in the plane of the three centres.
    """
    out = []
    for s in stable:
        c = [(radius * math.cos(math.radians(a)), radius * math.sin(math.radians(a)),
              e + math.sqrt(l * l - radius * radius) - si * step) for a, l, e, si in zip(angles, arms, endstops, s)]
        sub = lambda u, v: [u[k] - v[k] for k in range(3)]
        dot = lambda u, v: sum(u[k] * v[k] for k in range(3))
        e21, e31 = sub(c[1], c[0]), sub(c[2], c[0])
        d = math.sqrt(dot(e21, e21))
        ex = [v / d for v in e21]
        i = dot(ex, e31)
        ey_raw = [e31[k] - i * ex[k] for k in range(3)]
        ny = math.sqrt(dot(ey_raw, ey_raw))
        ey = [v / ny for v in ey_raw]
        ez = [ex[1] * ey[2] - ex[2] * ey[1], ex[2] * ey[0] - ex[0] * ey[2], ex[0] * ey[1] - ex[1] * ey[0]]
        j = dot(ey, e31)
        r1, r2, r3 = (l * l for l in arms)
        x = (r1 - r2 + d * d) / (2 * d)
        y = (r1 - r3 + i * i + j * j) / (2 * j) - i * x / j
        z = -math.sqrt(r1 - x * x - y * y)
        out.append([c[0][k] + x * ex[k] + y * ey[k] + z * ez[k] for k in range(3)])
    return np.array(out)


@pytest.mark.parametrize("model", [NOMINAL, SAVED], ids=["nominal", "saved"])
def test_positions_from_stable_positions_equal_klippers_formulas(model):
    ours = model.position(STABLE)
    theirs = klipper_formulas(model.radius, model.angles, model.arms, model.endstops, STEP, STABLE)
    assert np.max(np.abs(ours - theirs)) <= 1e-9


def test_abs_endstops_and_towers():
    m = SAVED
    for i in range(3):
        assert m.abs_endstops()[i] == pytest.approx(m.endstops[i] + math.sqrt(m.arms[i] ** 2 - m.radius ** 2),
                                                    abs=1e-12)
        a = math.radians(m.angles[i])
        assert np.allclose(m.towers()[i], [m.radius * math.cos(a), m.radius * math.sin(a)], atol=1e-12)


def test_at_the_endstops_the_nozzle_is_at_position_endstop_over_the_centre():
    """Klipper's meaning of position_endstop, with equal endstops and arms on a symmetric printer."""
    p = NOMINAL.position(np.zeros((1, 3)))[0]
    assert np.allclose(p, [0.0, 0.0, 297.05], atol=1e-9)


def test_round_trip_stable_position_to_position_and_back():
    rng = np.random.default_rng(3)
    xyz = np.column_stack([rng.uniform(-80, 80, (50, 2)), rng.uniform(-5, 100, 50)])
    for m in (NOMINAL, SAVED):
        stable = m.stable_position(xyz)
        assert np.max(np.abs(m.position(stable) - xyz)) <= 1e-9
        # steps are ~3e6: their rounding is 3e6·eps
        assert np.max(np.abs(m.stable_position(m.position(STABLE)) - STABLE)) <= 3e6 * 64 * EPS


def test_jacobian_against_central_differences():
    rng = np.random.default_rng(7)
    xyz = np.column_stack([rng.uniform(-80, 80, (20, 2)), rng.uniform(0, 50, 20)])
    stable = SAVED.stable_position(xyz)
    _, jac = SAVED.position_jacobian(stable, EXTENDED + ("angle_c",))
    names = EXTENDED + ("angle_c",)
    h = 1e-5
    x = SAVED.vector(names)
    for k in range(len(names)):
        step = h * np.eye(len(names))[k]
        num = (SAVED.with_vector(names, x + step).position(stable)
               - SAVED.with_vector(names, x - step).position(stable)) / (2 * h)
        # truncation h²·|p'''| (mm per unit³ ≈ 1) plus rounding 400 mm·eps/h
        assert np.max(np.abs(jac[:, :, k] - num)) <= 1e-8 + 400 * 8 * EPS / h, names[k]


def test_parameter_vectors():
    assert SAVED.with_vector(BASIC, SAVED.vector(BASIC)) == SAVED
    moved = NOMINAL.with_vector(("arm_b", "endstop_c", "angle_c"), (334.0, 296.0, 91.0))
    assert moved.arms == (333.0, 334.0, 333.0) and moved.endstops[2] == 296.0 and moved.angles[2] == 91.0


def test_unreachable_points_and_rods():
    with pytest.raises(Unreachable):
        NOMINAL.stable_position([[400.0, 0.0, 0.0]])
    with pytest.raises(Unreachable):
        NOMINAL.position_from_heights([[0.0, 0.0, 1000.0]])
    with pytest.raises(Unreachable):
        KlipperDelta(200.0, (210, 330, 90), (150, 333, 333), (297, 297, 297))


def test_analyze_object_and_distances():
    first, second = object_points()
    d = np.linalg.norm(first - second, axis=1)
    assert np.allclose(d, 65.0)                      # ridge to ridge: 65 mm on the object at scale 1
    assert np.allclose(analyze_distances([74] * 6, [9, 8, 7], [74] * 6, [9] * 6)[:6], [65, 67, 66, 65, 67, 66])
    s1, s2 = analyze_stable_pairs(NOMINAL)
    assert np.allclose(NOMINAL.position(s1), first, atol=1e-9)
    with pytest.raises(ValueError):
        analyze_distances([74] * 5, [9] * 3, [74] * 6, [9] * 6)
