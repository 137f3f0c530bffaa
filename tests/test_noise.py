"""Measurement noise: the --noise option (docs/cli.md) and the standard deviations it sets."""
import re
from dataclasses import fields

import pytest

from gcal.errors import GcalInputError
from gcal.io.noise import MAX_SIGMA, MIN_SIGMA, Noise


def test_noise_parse_sets_given_keys_and_keeps_defaults():
    noise = Noise.parse(" q=1e-6, angle = 3e-5")
    assert (noise.q, noise.angle) == (1e-6, 3e-5)
    assert (noise.position, noise.orientation, noise.lock) == (Noise().position, Noise().orientation, Noise().lock)


@pytest.mark.parametrize("text", [None, ""])
def test_noise_parse_of_nothing_is_the_default(text):
    assert Noise.parse(text) == Noise()


@pytest.mark.parametrize("text, expected", [
    ("q", "'q' is not key=value"),
    ("weight=1", "'weight=1' is not key=value"),
    ("q=1e-6,", "'' is not key=value"),
    ("q=small", "q must be a number, got 'small'"),
    ("position=0", "'position' must be a positive number"),
    ("angle=-1e-5", "'angle' must be a positive number"),
    ("q=nan", "'q' must be a positive number"),
    ("q=inf", "'q' must be a positive number"),
])
def test_noise_parse_rejects(text, expected):
    with pytest.raises(GcalInputError, match=re.escape(expected)) as caught:
        Noise.parse(text)
    assert "\n" not in str(caught.value)


def test_noise_scaled_multiplies_every_deviation():
    noise = Noise.parse("q=1e-6")
    scaled = noise.scaled(2.0)
    for f in fields(Noise):
        assert getattr(scaled, f.name) == 2.0 * getattr(noise, f.name), f.name


@pytest.mark.parametrize("text, words", [
    (f"q={MIN_SIGMA / 10:g}", "not a plausible standard deviation"),
    (f"position={MAX_SIGMA * 10:g}", "not a plausible standard deviation"),
    ("q=2e-6,q=3e-6", "q is given twice"),
])
def test_noise_parse_refuses_implausible_or_repeated_values(text, words):
    with pytest.raises(GcalInputError, match=words):
        Noise.parse(text)


def test_noise_parse_accepts_the_plausible_bounds_themselves():
    noise = Noise.parse(f"q={MIN_SIGMA!r},lock={MAX_SIGMA!r}")
    assert (noise.q, noise.lock) == (MIN_SIGMA, MAX_SIGMA)


@pytest.mark.parametrize("value", [0, -1e-6, float("nan"), float("inf"), True, "1e-6"])
def test_a_noise_must_be_a_positive_finite_number(value):
    with pytest.raises(GcalInputError, match="must be a positive number"):
        Noise(angle=value)
