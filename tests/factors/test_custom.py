"""The glue of the custom factors (``gcal.factors._custom``): angle wrapping, the CustomFactor, the frame charts."""
import gtsam
import numpy as np
import pytest

from gcal.factors._custom import custom_factor, frame_jacobian, frame_of, wrap_angle
from gcal.model.lie import Frames
from gcal.model.parameters import Layout
from tests.tolerances import ROUNDING, rounding

PI = np.pi


def _in_range(w):
    return np.all((w > -PI) & (w <= PI))


def test_wrap_angle_keeps_pi_and_sends_minus_pi_to_pi():
    assert wrap_angle(np.array([PI]))[0] == PI and wrap_angle(np.array([-PI]))[0] == PI


def test_wrap_angle_on_both_sides_of_plus_and_minus_pi():
    above_pi, below_pi = np.nextafter(PI, 4.0), np.nextafter(PI, 0.0)
    above_minus_pi, below_minus_pi = np.nextafter(-PI, 0.0), np.nextafter(-PI, -4.0)
    a = np.array([above_pi, below_pi, above_minus_pi, below_minus_pi, PI + 1e-9, PI - 1e-9, -PI + 1e-9, -PI - 1e-9])
    w = wrap_angle(a)
    assert _in_range(w), w
    assert w[1] == below_pi and w[5] == PI - 1e-9 and w[6] == pytest.approx(-PI + 1e-9, abs=rounding(PI))
    assert w[4] == pytest.approx(-PI + 1e-9, abs=rounding(PI)) and w[7] == pytest.approx(PI - 1e-9, abs=rounding(PI))
    assert np.allclose(np.cos(w), np.cos(a), atol=ROUNDING) and np.allclose(np.sin(w), np.sin(a), atol=ROUNDING)


@pytest.mark.parametrize("k", [1, 2, 3, 10, 1000])
def test_wrap_angle_of_exact_multiples_of_pi(k):
    even = wrap_angle(np.array([2 * k * PI, -2 * k * PI]))
    odd = wrap_angle(np.array([(2 * k + 1) * PI, -(2 * k + 1) * PI]))
    assert np.all(np.abs(even) <= 4 * k * np.finfo(float).eps * PI), even        # 0, up to rounding of 2kπ
    assert _in_range(odd) and np.all(np.abs(np.abs(odd) - PI) <= 4 * k * np.finfo(float).eps * PI), odd


def test_wrap_angle_is_the_identity_inside_up_to_rounding_and_congruent_outside():
    rng = np.random.default_rng(0)
    inside = rng.uniform(-PI + 1e-12, PI, 1000)
    assert np.allclose(wrap_angle(inside), inside, rtol=0, atol=2 * np.finfo(float).eps * PI)
    outside = rng.uniform(-50, 50, 1000)
    w = wrap_angle(outside)
    assert _in_range(w)
    turns = (outside - w) / (2 * PI)
    assert np.allclose(turns, np.round(turns), atol=1e-12)


def test_custom_factor_copies_the_jacobians_only_when_asked():
    key = gtsam.symbol("x", 0)
    calls = []

    def evaluate(values):
        calls.append(1)
        x = values.atVector(key)
        return (2.0 * x)[None], [2.0 * np.eye(2)[None]]

    factor = custom_factor(gtsam.noiseModel.Unit.Create(2), [key], evaluate)
    values = gtsam.Values()
    values.insert(key, np.array([1.0, -3.0]))
    assert np.allclose(factor.unwhitenedError(values), [2.0, -6.0])
    linear = factor.linearize(values)
    A, b = linear.jacobian()
    assert np.allclose(A, 2.0 * np.eye(2)) and np.allclose(b, [-2.0, 6.0])


def test_frames_are_off_by_default_and_their_columns_are_the_only_nonzero_ones():
    layout = Layout()
    (R_I, t_I, C_I), (R_T, t_T, C_T) = frame_of(layout, np.zeros(layout.size), None)
    assert np.array_equal(R_I, np.eye(3)) and not t_I.any() and C_I is None and C_T is None
    framed = Layout(frame=True, target=True)
    g = np.zeros(framed.size)
    (R_I, _, C_I), (R_T, _, C_T) = frame_of(framed, g, Frames())
    assert C_I.shape == C_T.shape == (6, 6)
    H = frame_jacobian(framed, 3, np.ones((4, 3, 6)), C_I, np.ones((4, 3, 6)), C_T)
    nonzero = np.flatnonzero(np.abs(H).sum(axis=(0, 1)))
    allowed = set(range(framed.frame_slice.start, framed.frame_slice.stop)) | set(
        range(framed.target_slice.start, framed.target_slice.stop))
    assert H.shape == (4, 3, framed.size) and set(nonzero) <= allowed and nonzero.size > 0
