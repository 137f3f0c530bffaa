"""The linear delta on the seam (six pss rods): closures and their Jacobian, the rail chart, readings with a
tilting effector, the direct kinematics."""
from dataclasses import replace

import numpy as np
import pytest

from gcal.estimation.klipper_fit import disc_grid, project_to_klipper
from gcal.errors import GcalInputError
from gcal.model import kinematics
from gcal.model.delta import from_klipper, leg_readings, untilted_tool
from gcal.model.legs.pss import down_direction, tilts_from_file
from tests.delta_checks import assert_closure_jacobian_matches_central_differences
from tests.klipper_printer import SAVED

EPS = np.finfo(float).eps


def _tilted(delta=0.3e-3):
    robot = from_klipper(SAVED, "t", 0.08)
    lengths = robot.rod_lengths.copy()
    lengths[0, 0] += delta
    return replace(robot, rod_lengths=lengths)


def test_closure_jacobian_against_central_differences():
    rng = np.random.default_rng(5)
    tool = np.column_stack([rng.uniform(-0.06, 0.06, (6, 2)), rng.uniform(0.0, 0.05, 6)])
    assert_closure_jacobian_matches_central_differences(_tilted(), tool)


def test_exact_parallelograms_never_tilt_and_unequal_rods_do():
    tool = np.column_stack([disc_grid(0.08, 3), np.zeros(37)])
    _, R = from_klipper(SAVED, "t", 0.08).readings_at(tool)
    assert np.max(np.abs(R - np.eye(3))) <= 1e-12
    q, R = _tilted().readings_at(tool)
    r = _tilted().closure(q, R, tool)
    assert np.max(np.abs(r)) <= 1e-13
    tilt = np.max(np.abs(R - np.eye(3)))
    assert 1e-3 < tilt < 1e-2          # about 0.3 mm over the 50 mm between the rods


def test_projection_of_an_exact_delta_is_klippers_model():
    proj = project_to_klipper(from_klipper(SAVED, "t", 0.08))
    names = ("delta_radius", "angle_a", "angle_b", "angle_c", "endstop_a", "endstop_b", "endstop_c",
             "arm_a", "arm_b", "arm_c")
    truth = np.r_[SAVED.radius, SAVED.angles, SAVED.endstops, SAVED.arms]
    assert np.max(np.abs(proj.fit.model.vector(names) - truth)) <= 1e-9
    assert proj.height_error_max <= 1e-9


def test_projection_leaves_a_height_error_growing_with_the_rod_difference():
    small, large = project_to_klipper(_tilted(0.1e-3)), project_to_klipper(_tilted(0.3e-3))
    assert 0 < small.height_error_max < large.height_error_max
    assert small.height_error_rms <= small.height_error_max


def test_the_rail_chart_is_regular_at_a_vertical_rail_and_its_jacobian_matches_central_differences():
    h = 1e-6
    for tx, ty in ((0.0, 0.0), (0.03, -0.02), (0.5, 0.8)):
        H = []
        u = down_direction(np.array(tx), np.array(ty), H)
        num = np.column_stack([(down_direction(tx + h, ty) - down_direction(tx - h, ty)) / (2 * h),
                               (down_direction(tx, ty + h) - down_direction(tx, ty - h)) / (2 * h)])
        # truncation h²·|u'''| (|u'''| ≤ 6 on this chart) and rounding eps/h
        assert np.max(np.abs(H[0] - num)) <= 6 * h ** 2 + 4 * EPS / h
        assert abs(np.linalg.norm(u) - 1.0) <= 4 * EPS
        singular = np.linalg.svd(H[0], compute_uv=False)
        assert singular[-1] >= 0.2          # two independent directions of tilt, also at the vertical
        assert np.max(np.abs(u @ H[0])) <= 4 * EPS
        back = tilts_from_file(u[None], "rail_direction")[0]
        assert np.max(np.abs(back - [tx, ty])) <= 16 * EPS


def test_the_robot_file_refuses_a_rail_that_does_not_point_down():
    with pytest.raises(GcalInputError, match="'rail_direction' row 2 is more than 60° from the downward vertical"):
        tilts_from_file(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]), "rail_direction")


def test_the_seam_robot_has_six_pss_rods_two_per_carriage_with_one_reading_each():
    delta = _tilted()
    robot = delta.robot()
    assert robot.architecture == "pss" and robot.n_legs == 6
    np.testing.assert_array_equal(robot.leg_parameters[:, 2], delta.rod_lengths.reshape(6))
    np.testing.assert_array_equal(leg_readings([[1.0, 2.0, 3.0]]), [[1.0, 1.0, 2.0, 2.0, 3.0, 3.0]])
    rng = np.random.default_rng(11)
    tool = np.column_stack([rng.uniform(-0.06, 0.06, (8, 2)), rng.uniform(0.0, 0.08, 8)])
    q, R = delta.readings_at(tool)
    # the seam's own closed-form reading of every rod at that pose is its carriage's reading
    seam_q = kinematics.readings(R, tool, robot)
    assert np.max(np.abs(seam_q - leg_readings(q))) <= 1e-12


@pytest.mark.parametrize("rod_difference", [0.0, 0.3e-3])
def test_the_direct_kinematics_through_the_seam_recovers_the_tool_and_the_tilt(rod_difference):
    delta = _tilted(rod_difference)
    rng = np.random.default_rng(12)
    tool = np.column_stack([rng.uniform(-0.06, 0.06, (10, 2)), rng.uniform(0.0, 0.08, 10)])
    q, R = delta.readings_at(tool)
    R_dk, t_dk, converged = delta.tool_at(q)
    assert converged.all()
    # Newton stops below 1e-13 m of closure; the pose Jacobian's condition (~1e2) scales it
    assert np.max(np.abs(t_dk - tool)) <= 1e-11
    assert np.max(np.abs(R_dk - R)) <= 1e-10
    if rod_difference == 0.0:
        assert np.max(np.abs(untilted_tool(delta, q) - tool)) <= 1e-12
