"""The robot description, its TOML file and its parameter vector."""
import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from gcal.errors import GcalInputError
from gcal.factors.encoders import offset_name, robot_offsets
from gcal.factors.inclinometers import gamma_of
from gcal.factors.registry import geometry_vector, nominal_values
from gcal.model.parameters import Layout
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot, robot_toml, save_robot


def assert_same_robot(a, b):
    assert (a.name, a.leg_length) == (b.name, b.leg_length)
    for attr in ("base", "platform", "offsets"):
        np.testing.assert_array_equal(getattr(a, attr), getattr(b, attr), err_msg=attr)
    assert nominal_values(a) == nominal_values(b)          # gamma, encoder offsets, pivots, … own or nominal


def perturbed_robot(seed, name="calibrated \"cell 2\" C:\\robots\\ [JOINT_0] <b>"):
    rng = np.random.default_rng(seed)
    return replace(TABLE_1, name=name,
                   base=TABLE_1.base + rng.normal(scale=1e-3, size=(6, 3)),
                   platform=TABLE_1.platform + rng.normal(scale=1e-3, size=(6, 3)),
                   offsets=TABLE_1.offsets + rng.normal(scale=1e-3, size=6),
                   measured={"gamma": np.pi / 2 + 1e-3} | {offset_name(leg, j): rng.normal(scale=1e-3)
                                                           for leg in range(1, 7) for j in (1, 2)})


@pytest.mark.parametrize("robot", [TABLE_1, perturbed_robot(0)], ids=["table-1", "perturbed"])
def test_toml_round_trip(tmp_path, robot):
    path = tmp_path / "robot.toml"
    save_robot(robot, path)
    assert_same_robot(load_robot(path), robot)
    assert list(tmp_path.iterdir()) == [path]          # no temporary file left behind


def test_a_name_with_a_newline_is_written_escaped_and_refused_when_read(tmp_path):
    robot = perturbed_robot(1, name="cell 2\nrecalibrated")
    save_robot(robot, tmp_path / "robot.toml")
    assert 'name = "cell 2\\u000Arecalibrated"' in (tmp_path / "robot.toml").read_text()    # one TOML line
    with pytest.raises(GcalInputError, match="'name': contains a line feed"):
        load_robot(tmp_path / "robot.toml")


def test_no_file_means_table_1():
    assert load_robot(None) is TABLE_1


def test_name_defaults_to_file_stem(tmp_path):
    path = tmp_path / "cell7.toml"
    path.write_text(robot_text(name=None))
    assert load_robot(path).name == "cell7"


def robot_text(**changes):
    """Table 1's TOML with keys replaced by ``changes`` (value text), or removed (``None``)."""
    entries = dict(line.split(" = ", 1) for line in robot_toml(TABLE_1).splitlines())
    entries.update(changes)
    return "".join(f"{key} = {value}\n" for key, value in entries.items() if value is not None)


def load_error(tmp_path, text):
    path = tmp_path / "robot.toml"
    path.write_text(text)
    with pytest.raises(GcalInputError) as caught:
        load_robot(path)
    message = str(caught.value)
    assert message.startswith(f"robot file {path}: ") and "\n" not in message
    return message


@pytest.mark.parametrize("key", ["base", "platform", "offsets", "leg_length"])
def test_missing_key_is_named(tmp_path, key):
    assert f"missing key {key!r}" in load_error(tmp_path, robot_text(**{key: None}))


def test_unknown_key_is_named(tmp_path):
    assert "unknown key 'colour'" in load_error(tmp_path, robot_text(colour='"red"'))


@pytest.mark.parametrize("key, value", [
    ("base", "[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 1.5, 0]]"),    # 5 points
    ("platform", "[[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 1.5], [0, 0.5]]"),      # 2 coordinates
    ("offsets", "[0.85, 0.85]"),
    ("encoder_offsets", "[[0, 0, 0]]"),
    ("leg_length", "[0.86, 1.0, 1.2]"),
    ("leg_length", "1.0"),
])
def test_wrong_shape_names_the_key(tmp_path, key, value):
    assert repr(key) in load_error(tmp_path, robot_text(**{key: value}))


@pytest.mark.parametrize("key, value", [
    ("base", '[[0, 0, "a"], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 1.5, 0], [0, 0.5, 0]]'),
    ("offsets", '[0.85, 0.85, "n/a", 0.85, 0.85, 0.85]'),
    ("leg_length", '["short", "long"]'),
    ("gamma", '"right angle"'),
])
def test_non_numeric_value_names_the_key(tmp_path, key, value):
    assert repr(key) in load_error(tmp_path, robot_text(**{key: value}))


def test_non_finite_value_names_the_key(tmp_path):
    assert "'offsets' contains a non-finite value" in load_error(tmp_path, robot_text(offsets="[nan, 0.85, 0.85, 0.85, 0.85, 0.85]"))


def test_leg_range_must_be_increasing(tmp_path):
    assert "'leg_length' must be [min, max]" in load_error(tmp_path, robot_text(leg_length="[1.2, 0.86]"))


def test_bad_toml(tmp_path):
    assert "not valid TOML" in load_error(tmp_path, "base = [[0, 0, 0]\n")


def test_missing_file(tmp_path):
    with pytest.raises(GcalInputError, match="no such file"):
        load_robot(tmp_path / "absent.toml")


LAYOUT = Layout(measured=("gamma", "t1off2"))


def test_vector_and_with_vector_round_trip():
    robot = perturbed_robot(2)
    g = np.random.default_rng(3).normal(size=LAYOUT.size)
    new = robot.with_vector(LAYOUT, g, name="estimate")
    np.testing.assert_array_equal(geometry_vector(new, LAYOUT), g)
    assert_same_robot(robot.with_vector(LAYOUT, geometry_vector(robot, LAYOUT)), robot)
    with pytest.raises(GcalInputError, match="no value of 'gamma'"):
        TABLE_1.vector(LAYOUT)                            # the nominal values come from the measurement types
    assert geometry_vector(TABLE_1, LAYOUT)[-2:].tolist() == [math.pi / 2, 0.0]
    assert new.name == "estimate" and new.leg_length == robot.leg_length


def test_vector_entries_follow_the_parameter_names():
    robot = perturbed_robot(4)
    g = geometry_vector(robot, LAYOUT)

    def by_name(name):
        if name == "gamma":
            return gamma_of(robot)
        if name.startswith("qoff"):
            return robot.offsets[int(name[4]) - 1]
        if name.startswith("t"):                          # t<angle>off<leg>
            return robot_offsets(robot)[int(name[5]) - 1, int(name[1]) - 1]
        points = robot.base if name[1] == "A" else robot.platform
        return points[int(name[2]) - 1, "xyz".index(name[0])]

    assert LAYOUT.names[-2:] == ("gamma", "t1off2")
    np.testing.assert_array_equal(g, [by_name(name) for name in LAYOUT.names])


def test_with_vector_keeps_encoder_offsets_outside_the_layout():
    robot = perturbed_robot(5)
    new = robot.with_vector(LAYOUT, np.zeros(LAYOUT.size))
    kept = np.ones((6, 2), dtype=bool)
    kept[1, 0] = False                                    # t1off2 is in the layout
    np.testing.assert_array_equal(robot_offsets(new)[kept], robot_offsets(robot)[kept])
    assert robot_offsets(new)[1, 0] == 0.0 and gamma_of(new) == 0.0


def _calibrated_file(tmp_path, method, **options):
    import gcal
    sim = gcal.simulate(method, seed=3, **options)
    frame = {"frame": "base"} if method == "position" else {}
    robot = gcal.calibrate(sim.campaign, **frame).robot
    path = tmp_path / f"{method}.toml"
    save_robot(robot, path)
    return robot, path


@pytest.mark.parametrize("method", ["position", "ballbar"])
def test_a_calibration_without_inclinometers_or_encoders_writes_neither_gamma_nor_encoder_offsets(tmp_path, method):
    robot, path = _calibrated_file(tmp_path, method)
    data = tomllib.loads(path.read_text())
    assert "gamma" not in data and "encoder_offsets" not in data
    assert ("ballbar" in data) == (method == "ballbar")
    back = load_robot(path)
    assert gamma_of(back) == gamma_of(robot) == math.pi / 2 and not robot_offsets(back).any()
    np.testing.assert_array_equal(geometry_vector(back, Layout()), geometry_vector(robot, Layout()))


def test_an_inclinometer_calibration_writes_the_gamma_it_estimated(tmp_path):
    robot, path = _calibrated_file(tmp_path, "inclinometers")
    assert gamma_of(robot) != math.pi / 2 and tomllib.loads(path.read_text())["gamma"] == gamma_of(robot)
    assert gamma_of(load_robot(path)) == gamma_of(robot)


def test_the_robot_file_holds_each_measurement_types_unknowns_where_the_type_says(tmp_path):
    """gamma and the encoder offsets are top-level keys, the ball bar's pivots a table; each read back exactly."""
    measured = {"gamma": 1.4, offset_name(3, 2): -2e-3, "bar_xA": 0.1, "bar_yA": 0.2, "bar_zA": -0.05}
    robot = replace(TABLE_1, measured=measured)
    text = robot_toml(robot)
    lines = text.splitlines()
    assert lines.index("gamma = 1.4") == 5                                # after the leg range
    assert lines[6].startswith("encoder_offsets = [[0.0, 0.0], [0.0, 0.0], [0.0, -0.002]")
    assert lines[7:] == ["[ballbar]", "base = [0.1, 0.2, -0.05]"]       # the platform pivot was not given: not written
    (tmp_path / "r.toml").write_text(text)
    back = load_robot(tmp_path / "r.toml")
    assert nominal_values(back) == nominal_values(robot)
    assert {k: v for k, v in back.measured.items() if v} == measured
