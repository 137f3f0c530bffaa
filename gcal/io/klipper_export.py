"""The block of Klipper settings that ``gcal export --format klipper`` writes for pasting into printer.cfg."""
from gcal.model.klipper_delta import TOWERS, KlipperDelta
from gcal.model.klipper_rotary import KlipperRotaryDelta


def klipper_block(model: KlipperDelta, robot_name: str, print_radius_mm: float, n_points: int,
                  height_error_max_um: float, height_error_rms_um: float, xy_error_max_um: float) -> str:
    """The ``[printer]`` and ``[stepper_a|b|c]`` lines of ``model`` (six decimals, as Klipper saves them).

    The header says what the reduced model leaves over the printable disc,
    and where to paste: at the end of printer.cfg's main part, above the
    SAVE_CONFIG block. There a value overrides an earlier one of the same
    section and key, and a value of the main part overrides the block's.
    """
    lines = _header("delta", "no rail tilt", robot_name, print_radius_mm, n_points, height_error_max_um,
                    height_error_rms_um, xy_error_max_um, " Run no DELTA_CALIBRATE afterwards: it would replace them.")
    lines += [
        "[printer]",
        f"delta_radius: {model.radius:.6f}",
    ]
    for i, t in enumerate(TOWERS):
        lines += ["", f"[stepper_{t}]", f"angle: {model.angles[i]:.6f}", f"arm_length: {model.arms[i]:.6f}",
                  f"position_endstop: {model.endstops[i]:.6f}"]
    return "\n".join(lines) + "\n"


def rotary_klipper_block(model: KlipperRotaryDelta, robot_name: str, print_radius_mm: float, n_points: int,
                         height_error_max_um: float, height_error_rms_um: float, xy_error_max_um: float) -> str:
    """The ``[printer]`` and ``[stepper_a|b|c]`` lines of a rotary delta's ``model``, headed as :func:`klipper_block`'s."""
    lines = _header("rotary delta", "one shoulder radius and height", robot_name, print_radius_mm, n_points,
                    height_error_max_um, height_error_rms_um, xy_error_max_um, "")
    lines += [
        "[printer]",
        f"shoulder_radius: {model.shoulder_radius:.6f}",
        f"shoulder_height: {model.shoulder_height:.6f}",
    ]
    for i, t in enumerate(TOWERS):
        lines += ["", f"[stepper_{t}]", f"angle: {model.angles[i]:.6f}",
                  f"upper_arm_length: {model.upper_arms[i]:.6f}", f"lower_arm_length: {model.lower_arms[i]:.6f}",
                  f"position_endstop: {model.endstops[i]:.6f}"]
    return "\n".join(lines) + "\n"


def _header(kind, also_not, robot_name, print_radius_mm, n_points, height_error_max_um, height_error_rms_um,
            xy_error_max_um, after) -> list[str]:
    """The block's comment lines: what Klipper's model of ``kind`` leaves over the disc, and where to paste."""
    name = " ".join(robot_name.split())[:200]
    return [
        f"# Klipper's {kind} geometry for {name}, written by gcal export --format klipper.",
        f"# Klipper's model has no effector tilt and {also_not}: fitted to the tool position over the",
        f"# printable disc (print_radius {print_radius_mm:.6g} mm, {n_points} points on the bed), it leaves a",
        f"# bed-height error of {height_error_max_um:.2f} um at most, {height_error_rms_um:.2f} um RMS (xy: "
        f"{xy_error_max_um:.2f} um at most).",
        "# A bed mesh must absorb that height error.",
        "# Paste at the end of printer.cfg's main part, above the SAVE_CONFIG block: these values then",
        f"# override earlier ones and the block's.{after}",
        "",
    ]
