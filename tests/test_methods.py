"""The measurement methods of §4 and their options (docs/cli.md): parsing, layouts, equations per configuration."""
import math

import pytest

from gcal.errors import GcalInputError
from gcal.io.methods import METHODS, MethodSpec
from gcal.model.parameters import Layout


@pytest.mark.parametrize("method", ["pose", "position", "inclinometers"])
def test_methods_without_options(method):
    spec = MethodSpec.from_options(method)
    assert (spec.method, spec.locked, spec.encoders) == (method, (), ())
    assert spec.layout() == Layout(measured=("gamma",) if method == "inclinometers" else ())


def test_locked_labels_are_parsed_and_normalised():
    assert MethodSpec.from_options("locked", " u1, S4 ").locked == ("U1", "S4")
    assert MethodSpec.from_options("locked").locked == ("U1", "S4")      # the default


def test_encoder_angles_are_parsed():
    assert MethodSpec.from_options("encoders", "", "1.1, 3.2,6.1").encoders == ((1, 1), (3, 2), (6, 1))
    assert MethodSpec.from_options("encoders").encoders == ((1, 1),)    # the default


def test_encoder_offsets_enter_the_layout():
    spec = MethodSpec("encoders", encoders=((1, 1), (3, 2)), encoder_offsets=True)
    assert spec.layout() == Layout(measured=("t1off1", "t2off3"))


BAD_OPTIONS = {
    "unknown-method": (("laser",), "unknown method 'laser'"),
    "locked-U7": (("locked", "U7"), "lock label 'U7' names no joint"),
    "locked-X1": (("locked", "X1"), "lock label 'X1' names no joint"),
    "locked-S-without-leg": (("locked", "U1,S"), "lock label 'S' names no joint"),
    "locked-empty-list": (("locked", ","), "needs at least one locked joint"),
    "encoders-no-dot": (("encoders", None, "1"), "'1' is not i.j"),
    "encoders-letters": (("encoders", None, "a.b"), "'a.b' is not i.j"),
    "encoders-trailing-comma": (("encoders", None, "1.1,"), "'' is not i.j"),
    "encoders-leg-7": (("encoders", None, "7.1"), "encoder 7.1 names no U-joint angle"),
    "encoders-angle-3": (("encoders", None, "2.3"), "encoder 2.3 names no U-joint angle"),
    "encoders-twice": (("encoders", None, "1.1,1.1"), "listed twice"),
    "locked-option-for-pose": (("pose", "U1"), "--locked is only for method 'locked'"),
    "locked-option-for-encoders": (("encoders", "U1"), "--locked is only for method 'locked'"),
    "encoders-option-for-position": (("position", None, "1.1"), "--encoders is only for method 'encoders'"),
    "encoders-option-for-locked": (("locked", "U1", "1.1"), "--encoders is only for method 'encoders'"),
}


@pytest.mark.parametrize("options, expected", BAD_OPTIONS.values(), ids=BAD_OPTIONS.keys())
def test_bad_method_options(options, expected):
    with pytest.raises(GcalInputError, match=expected):
        MethodSpec.from_options(*options)


SPECS = [MethodSpec("pose"), MethodSpec("position"), MethodSpec("inclinometers"),
         MethodSpec("locked", locked=("U1", "S4")), MethodSpec("encoders", encoders=((1, 1), (3, 2)))]


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.method)
def test_default_campaign_size_gives_about_four_equations_per_parameter(spec):
    """The paper's choice (§4): n = ⌈4 · parameters / equations per configuration⌉ (lock sets add their own)."""
    n = spec.default_configurations()
    assert n * spec.equations_per_configuration >= 4 * spec.layout().size
    assert (n - 1 - len(spec.locked)) * spec.equations_per_configuration < 4 * spec.layout().size


def test_equations_per_configuration_count_what_each_method_measures():
    eq = {s.method: s.equations_per_configuration for s in SPECS}
    assert eq["pose"] == 6 and eq["position"] == 3 and eq["inclinometers"] == 2
    assert eq["encoders"] == 2 and math.isclose(eq["locked"], 2.5)


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.method)
def test_describe_names_the_method_and_its_options_and_parses_back(spec):
    text = spec.describe()
    assert text.split()[0] == spec.method and spec.method in METHODS
    if spec.method == "locked":
        assert MethodSpec.from_options("locked", ",".join(spec.locked)) == spec and "U1" in text
    if spec.method == "encoders":
        assert "1.1" in text and "3.2" in text
