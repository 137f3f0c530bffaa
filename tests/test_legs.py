"""The leg types of ``gcal.model.legs``: their closures, readings and Jacobians, the direct kinematics on
them, the leg factor, and their robot files (``robots/hexaglide.toml``, ``robots/rotary_hexapod.toml``)."""
from dataclasses import replace
from pathlib import Path

import gtsam
import numpy as np
import pytest

from gcal.factors.registry import geometry_vector
from gcal.cli import main
from gcal.errors import GcalInputError
from gcal.factors import keys
from gcal.factors.leg_length import PAIR_WEIGHT, make_leg_length_factor
from gcal.io.delta_files import read_delta_robot
from gcal.io.rotary_delta_files import read_rotary_delta_robot
from gcal.io.methods import MethodSpec
from gcal.model import kinematics
from gcal.model.legs import LEG_TYPES, leg_type
from gcal.model.robot import TABLE_1
from gcal.io.robot_file import load_robot, robot_toml, save_robot
from gcal.simulation.sampling import sample_poses
from tests.factors.jacobians import ATOL, assert_jacobians_match_numerical, unit_noise
from tests.tolerances import ROUNDING, rounding

ROBOTS = Path(__file__).resolve().parent.parent / "robots"
HEXAGLIDE = load_robot(ROBOTS / "hexaglide.toml")
ROTARY = load_robot(ROBOTS / "rotary_hexapod.toml")
DELTA_FILE = read_delta_robot(ROBOTS / "delta_printer.toml")
DELTA = DELTA_FILE.robot()     # six pss rods, two per carriage
ROTARY_DELTA_FILE = read_rotary_delta_robot(ROBOTS / "rotary_delta.toml")
ROTARY_DELTA = ROTARY_DELTA_FILE.robot()     # six rss rods, two per crank
NEW = {"pus": HEXAGLIDE, "rus": ROTARY, "pss": DELTA, "rss": ROTARY_DELTA}
H = 1e-6   # central-difference step (m, rad): truncation ~H² and rounding ~1e-16/H, both below 1e-9


def _poses(robot, n=20, seed=0):
    rng = np.random.default_rng(seed)
    if robot is DELTA:     # a delta's effector has three degrees of freedom: tool points in its printable disc
        tool = np.column_stack([rng.uniform(-0.05, 0.05, (n, 2)), rng.uniform(0.0, 0.1, n)])
        return DELTA_FILE.readings_at(tool)[1], tool
    if robot is ROTARY_DELTA:
        tool = np.column_stack([rng.uniform(-0.05, 0.05, (n, 2)), rng.uniform(0.0, 0.1, n)])
        return ROTARY_DELTA_FILE.readings_at(tool)[1], tool
    return sample_poses(robot, n, rng)


def _central(f, x, h=H):
    """Central differences of ``f`` ``(…)`` by every entry of the array ``x``: ``(…, x.size)``."""
    cols = []
    for j in range(x.size):
        d = np.zeros(x.size)
        d[j] = h
        cols.append((f(x + d.reshape(x.shape)) - f(x - d.reshape(x.shape))) / (2 * h))
    return np.stack(cols, axis=-1)


def test_the_registry_lists_the_three_types_and_refuses_others():
    assert list(LEG_TYPES) == ["ups", "pus", "rus", "pss", "rss"]
    with pytest.raises(GcalInputError, match="unknown architecture 'delta'"):
        leg_type("delta")
    assert LEG_TYPES["ups"].fixed_base_joint and not LEG_TYPES["pus"].fixed_base_joint


@pytest.mark.parametrize("arch", ["pus", "rus", "pss", "rss"])
def test_the_reading_closes_the_leg_and_its_branch_moves_the_reading(arch):
    robot = NEW[arch]
    R, t = _poses(robot)
    legs = robot.leg_type
    p = kinematics.platform_points(R, t, robot.platform)
    s = legs.stroke(robot.base, robot.leg_parameters, p)
    assert np.all(np.isfinite(s))
    np.testing.assert_allclose(legs.closure(robot.base, robot.leg_parameters, s, p), 0.0, atol=1e-12)
    assert np.all(legs.transmission(robot.base, robot.leg_parameters, s, p) > 0.1)   # not the other branch's pose


@pytest.mark.parametrize("arch", ["pus", "rus", "pss", "rss"])
def test_attachment_and_rod_jacobians_match_central_differences(arch):
    robot = NEW[arch]
    legs, x = robot.leg_type, robot.leg_parameters
    s = np.random.default_rng(1).uniform(*robot.leg_length, (4, robot.n_legs))
    Hf, Hl = [], []
    legs.attachment(x, s, Hf)
    legs.rod(x, s, Hl)
    for i in range(robot.n_legs):
        def f_s(si, i=i):
            ss = s.copy()
            ss[:, i] = si[0]
            return legs.attachment(x, ss)[:, i]
        for k in range(len(s)):
            num = _central(lambda v: f_s(np.full(len(s), v[0]))[k], np.array([s[k, i]]))[..., 0]
            np.testing.assert_allclose(Hf[0][k, i], num, atol=1e-9)

        def f_x(xi, i=i):
            xx = x.copy()
            xx[i] = xi
            return np.concatenate([legs.attachment(xx, s)[:, i], legs.rod(xx, s)[:, i, None]], axis=-1)
        num = _central(f_x, x[i].copy())
        np.testing.assert_allclose(Hf[1][:, i], num[:, :3], atol=1e-9)
        np.testing.assert_allclose(Hl[1][:, i], num[:, 3], atol=1e-9)


@pytest.mark.parametrize("arch", ["pus", "rus", "pss", "rss"])
def test_reading_jacobians_match_central_differences(arch):
    robot = NEW[arch]
    legs, x, A0, qoff = robot.leg_type, robot.leg_parameters, robot.base, robot.offsets
    R, t = _poses(robot, 3, seed=2)
    p = kinematics.platform_points(R, t, robot.platform)
    Hq = []
    legs.reading(A0, x, qoff, p, Hq)
    d_p, d_a, d_x = Hq
    for k in range(len(p)):
        for i in range(robot.n_legs):
            def at(point=None, base=None, extra=None):
                pp, aa, xx = p[k:k + 1].copy(), A0.copy(), x.copy()
                if point is not None:
                    pp[0, i] = point
                if base is not None:
                    aa[i] = base
                if extra is not None:
                    xx[i] = extra
                return legs.reading(aa, xx, qoff, pp)[0, i]
            np.testing.assert_allclose(d_p[k, i], _central(lambda v: at(point=v), p[k, i].copy()), atol=1e-8)
            np.testing.assert_allclose(d_a[k, i], _central(lambda v: at(base=v), A0[i].copy()), atol=1e-8)
            np.testing.assert_allclose(d_x[k, i], _central(lambda v: at(extra=v), x[i].copy()), atol=1e-8)


@pytest.mark.parametrize("arch", ["pus", "rus", "pss", "rss"])
def test_the_leg_factor_matches_gtsams_numerical_derivative(arch):
    robot = NEW[arch]
    layout = robot.layout()
    rng = np.random.default_rng(3)
    R, t = _poses(robot, 3, seed=3)
    q = kinematics.readings(R, t, robot)
    for k in range(3):
        g = geometry_vector(robot, layout) + rng.normal(scale=1e-3, size=layout.size)
        factor = make_leg_length_factor(keys.pose(0), keys.GEOMETRY, q[k] + rng.normal(scale=1e-3, size=6), layout,
                                        unit_noise(6))
        # a delta's constraint rows are PAIR_WEIGHT times a reading: so are the numerical derivative's errors
        assert_jacobians_match_numerical(factor, {keys.pose(0): gtsam.Pose3(gtsam.Rot3(R[k]), t[k]),
                                                  keys.GEOMETRY: g},
                                         atol=ATOL * (PAIR_WEIGHT if robot.leg_type.rods_per_actuator == 2 else 1))


@pytest.mark.parametrize("arch", ["pus", "rus", "pss", "rss"])
def test_the_direct_kinematics_recovers_the_poses_from_home(arch):
    robot = NEW[arch]
    R, t = _poses(robot, 50, seed=4)
    q = kinematics.readings(R, t, robot)
    R2, t2, ok = kinematics.direct_kinematics(q, robot)
    assert ok.all()
    np.testing.assert_allclose(t2, t, atol=1e-9)
    np.testing.assert_allclose(R2, R, atol=1e-9)


def test_ups_closure_equals_the_leg_length_equation():
    """The generic closure and reading agree with Table 1's leg lengths (the ups formulas kept for speed)."""
    R, t = _poses(TABLE_1, 10, seed=5)
    legs = TABLE_1.leg_type
    p = kinematics.platform_points(R, t, TABLE_1.platform)
    np.testing.assert_allclose(legs.reading(TABLE_1.base, TABLE_1.leg_parameters, TABLE_1.offsets, p),
                               kinematics.readings(R, t, TABLE_1), atol=ROUNDING)
    A, ell = kinematics.closure_ends(kinematics.readings(R, t, TABLE_1), TABLE_1)
    np.testing.assert_allclose(np.linalg.norm(A - p, axis=-1), ell, atol=ROUNDING)


@pytest.mark.parametrize("arch", ["pus", "rus", "pss", "rss"])
def test_robot_file_round_trip(arch, tmp_path):
    robot = NEW[arch]
    save_robot(robot, tmp_path / "r.toml")
    again = load_robot(tmp_path / "r.toml")
    assert again.architecture == arch and again.leg_length == robot.leg_length
    for attr in ("base", "platform", "offsets", "leg_parameters"):
        np.testing.assert_allclose(getattr(again, attr), getattr(robot, attr), rtol=0, atol=ROUNDING)


def test_a_robot_file_without_architecture_is_ups(tmp_path):
    text = robot_toml(TABLE_1)
    assert "architecture" not in text
    (tmp_path / "r.toml").write_text(text)
    assert load_robot(tmp_path / "r.toml").architecture == "ups"


HEX_TEXT = (ROBOTS / "hexaglide.toml").read_text()
ROT_TEXT = (ROBOTS / "rotary_hexapod.toml").read_text()
BAD = {
    "unknown architecture": (HEX_TEXT.replace('"pus"', '"hexapod"'), ["'architecture'", "hexapod", "ups, pus, rus, pss"]),
    # a leg robot's keys under architecture = "delta": read as a delta robot file, which names what it lacks
    "leg keys in a delta file": (HEX_TEXT.replace('"pus"', '"delta"'), ["missing key", "'carriage'"]),
    "missing rail": ("\n".join(l for l in HEX_TEXT.splitlines() if not l.startswith("rail")), ["missing", "'rail'"]),
    "missing stroke": ("\n".join(l for l in HEX_TEXT.splitlines() if not l.startswith("stroke")), ["'stroke'"]),
    "leg_length for a pus": (HEX_TEXT.replace("stroke =", "leg_length ="), ["'stroke'"]),
    "zero rail": (HEX_TEXT.replace("rail = [[1.0, 0.0, 0.0]", "rail = [[0.0, 0.0, 0.0]"), ["'rail' row 1", "zero"]),
    "vertical rail": (HEX_TEXT.replace("rail = [[1.0, 0.0, 0.0]", "rail = [[0.0, 0.0, 1.0]"), ["'rail' row 1", "vertical"]),
    "short rail row": (HEX_TEXT.replace("rail = [[1.0, 0.0, 0.0]", "rail = [[1.0, 0.0]"), ["'rail' row 1"]),
    "negative rod": (HEX_TEXT.replace("rod = [1.0,", "rod = [-1.0,"), ["'rod' entry 1", "positive"]),
    "five rods": (HEX_TEXT.replace("rod = [1.0,", "rod = ["), ["'rod'", "6 numbers"]),
    "zero crank": (ROT_TEXT.replace("crank = [0.2,", "crank = [0.0,"), ["'crank' entry 1", "positive"]),
    "full-turn stroke": (ROT_TEXT.replace("stroke = [2.141592653589793, 4.141592653589793]", "stroke = [-4.0, 4.0]"),
                         ["'stroke'", "full turn"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_leg_table_is_one_exit_2_line(case, tmp_path, capsys):
    text, words = BAD[case]
    path = tmp_path / "r.toml"
    path.write_text(text)
    assert main(["identify", "--robot", str(path), "--method", "position"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err, err
    for w in words:
        assert w in err, err


@pytest.mark.parametrize("method", ["locked", "encoders"])
def test_locks_and_encoders_are_refused_on_rods_with_no_u_joint(method):
    assert not LEG_TYPES["pss"].base_ujoint and all(LEG_TYPES[t].base_ujoint for t in ("ups", "pus", "rus"))
    with pytest.raises(GcalInputError, match="'pss' legs") as info:      # a delta's rods: refused as a delta
        MethodSpec.from_options(method, architecture="pss")
    assert len(str(info.value).splitlines()) == 1


def test_a_wrong_architecture_layout_is_refused():
    with pytest.raises(GcalInputError, match="'ups' legs, robot 'hexaglide' has 'pus'"):
        geometry_vector(HEXAGLIDE, TABLE_1.layout())
    with pytest.raises(GcalInputError, match=r"leg_parameters. must have shape \(6, 3\)"):
        replace(TABLE_1, architecture="pus")
