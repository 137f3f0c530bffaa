"""The linear delta of the robot file: closures and their Jacobian, readings with a tilting effector."""
from dataclasses import replace

import numpy as np

from gcal.estimation.klipper_fit import disc_grid, project_to_klipper
from gcal.model.lie import expmap
from gcal.model.linear_delta import from_klipper
from tests.klipper_printer import SAVED

EPS = np.finfo(float).eps


def _tilted(delta=0.3e-3):
    robot = from_klipper(SAVED, "t", 0.08)
    lengths = robot.rod_lengths.copy()
    lengths[0, 0] += delta
    return replace(robot, rod_lengths=lengths)


def test_closure_jacobian_against_central_differences():
    robot = _tilted()
    rng = np.random.default_rng(5)
    tool = np.column_stack([rng.uniform(-0.06, 0.06, (6, 2)), rng.uniform(0.0, 0.05, 6)])
    q, R = robot.readings_at(tool)
    _, jac = robot.closure(q, R, tool, jacobian=True)
    h = 1e-6
    for k in range(6):
        e = h * np.eye(6)[k]

        def at(d):
            return robot.closure(q + d[:3], np.einsum("nij,jk->nik", R, expmap(d[3:])), tool)
        num = (at(e) - at(-e)) / (2 * h)
        # truncation h²·|r'''| (m per unit³ below 1) and rounding 1 m·eps/h
        assert np.max(np.abs(jac[:, :, k] - num)) <= h ** 2 + 16 * EPS / h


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
