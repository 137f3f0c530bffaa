"""The tables the ``gcal`` commands print (units: µm and µrad for errors and σ, mm and mrad for changes)."""
import math
import sys
from dataclasses import fields

import numpy as np

from gcal.estimation.identifiability import DEFAULT_THRESHOLD
from gcal.model.parameters import INSTRUMENT_FRAME_NAMES, TARGET_FRAME_NAMES, is_angle


def _cell(value, spec: str, width: int) -> str:
    """``value`` formatted by ``spec`` and right-aligned in ``width`` characters, with at least one space before
    it: a value too wide for its column widens the line instead of running into the column before."""
    return " " + format(value, spec).rjust(width - 1)


def _fmt_list(names, width=100):
    """Names on lines of at most ``width`` characters, continued under the table's value column."""
    text = " ".join(names) if names else "none"
    lines, line = [], ""
    for word in text.split():
        if len(line) + len(word) + 1 > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    lines.append(line)
    return ("\n" + " " * 20).join(lines)


def print_identifiability(ident, robot_name, seconds=None, out=None):
    """The ``gcal identify`` table: rank, the identifiable and non-identifiable sets, grouping, condition."""
    out = out or sys.stdout
    print(f"method            {ident.method}", file=out)
    print(f"robot             {robot_name}", file=out)
    print(f"configurations    {ident.n_configurations}   equations {ident.n_equations}   "
          f"parameters {len(ident.priority_order)}", file=out)
    print(f"rank              {ident.rank}", file=out)
    print(f"identifiable      {_fmt_list(ident.identifiable)}", file=out)
    print(f"non-identifiable  {_fmt_list(ident.non_identifiable)}", file=out)
    if ident.grouping:
        print("grouping          (identified value = parameter + Σ β·non-identifiable)", file=out)
        for name, row in ident.grouping.items():
            terms = " ".join(f"{b:+.4f}·{n}" for n, b in row.items())
            print(f"  {name:<6} ← {name} {terms}", file=out)
    print(f"condition number  {ident.condition_number:.4g} (identifiable columns of W, legs exact, unit weights)",
          file=out)
    gap = "∞ (nothing dropped)" if math.isinf(ident.rank_gap_decades) else f"{gap_text(ident.rank_gap_decades)} decades"
    print(f"rank gap          {gap}", file=out)
    if ident.threshold > DEFAULT_THRESHOLD:
        print(f"threshold         |R_jj| ≤ {ident.threshold:g} of a unit column is not identifiable "
              "(a delta's practical threshold, docs/model.md)", file=out)
    if ident.directions is not None:
        _print_directions(ident.directions, out)
    if seconds is not None:
        print(f"time              {seconds:.3f} s", file=out)


def _print_directions(named, out):
    """A delta's weak space in physical terms: each invisible combination, its dimension, and what is unnamed."""
    print(f"invisible         {named.named_dimension} of the {named.weak_dimension} directions not identified "
          f"are named (each within {named.tolerance:g} of the weak space):", file=out)
    for d in named.invisible:
        print(f"  {d.name}: {d.dimension} direction{'s' if d.dimension > 1 else ''}", file=out)
    if named.unnamed_dimension:
        print(f"  unnamed: {named.unnamed_dimension} direction{'s' if named.unnamed_dimension > 1 else ''} "
              "(docs/model.md)", file=out)


def noise_text(noise):
    """``--noise`` as it was understood, every key with its value (the registry's keys, in their order)."""
    return ",".join(f"{f.name}={getattr(noise, f.name):g}" for f in fields(noise))


def _units() -> dict:
    """Residual summary names -> (display units, factor from metres or radians), from the measurement registry."""
    from gcal.factors import registry     # loads GTSAM: not at the command's start-up
    return {name: (units, scale) for name, (_, units, scale) in registry.residual_displays().items()}


def _print_frame(label, frame, out):
    """Rotation (as a rotation vector, degrees), translation (m) and their σ."""
    from gcal.model.lie import logmap
    w = np.degrees(logmap(frame.rotation))
    s = frame.std
    print(f"{label:<13}rotation vector [{w[0]:.4f}, {w[1]:.4f}, {w[2]:.4f}]° (σ "
          f"{', '.join(f'{1e6 * x:.2f}' for x in s[:3])} µrad)", file=out)
    print(f"{'':<13}translation [{', '.join(f'{x:.6f}' for x in frame.translation)}] m (σ "
          f"{', '.join(f'{1e6 * x:.2f}' for x in s[3:])} µm)", file=out)


def print_calibration(result, before=None, after=None, out=None):
    """The ``gcal calibrate`` table: status, fit, rank, frames, each identifiable parameter, residuals, accuracy."""
    from gcal.api import nominal_label
    out = out or sys.stdout
    print(f"method       {result.method}", file=out)
    print(f"robot        {result.nominal.name}", file=out)
    print(f"status       {result.message} after {result.iterations} iterations ({result.seconds:.2f} s)", file=out)
    print_fit(result, out)
    print(f"rank         {result.rank} of {len(result.names)}; held at nominal: "
          f"{' '.join(n for n, i in zip(result.names, result.identifiable) if not i) or 'none'}", file=out)
    if result.measurement_frame is not None:
        _print_frame("instrument", result.measurement_frame, out)
        print(f"{'':<13}(instrument_T_base: a point p of the base frame is measured as R·p + t)", file=out)
    if result.target_frame is not None:
        _print_frame("target", result.target_frame, out)
        print(f"{'':<13}(ee_T_target: the measured target frame in F_E)", file=out)
    print("", file=out)
    print(f"{'parameter':<10}{'nominal':>12}{'estimate':>14}{'change':>12}{'σ':>11}", file=out)
    charts = set(INSTRUMENT_FRAME_NAMES + TARGET_FRAME_NAMES)
    for j, name in enumerate(result.names):
        if not result.identifiable[j] or name in charts:
            continue
        angle = is_angle(name, result.robot.architecture)
        print(f"{name:<10}{_cell(result.nominal_vector[j], '.6f', 12)}{_cell(result.estimate[j], '.8f', 14)}"
              f"{_cell((result.estimate[j] - result.nominal_vector[j]) * 1e3, '.4f', 10)} {'mrad' if angle else 'mm  '}"
              f"{_cell(result.std[j] * 1e6, '.2f', 9)} {'µrad' if angle else 'µm'}", file=out)
    print("", file=out)
    units = _units()
    if result.robot.leg_type.angular:           # the readings of a crank are angles
        units["q"] = ("µrad", units["q"][1])
    print("residual RMS " + "   ".join(f"{k} {v * units[k][1]:.3g} {units[k][0]}"
                                      for k, v in result.residual_rms.items()), file=out)
    if result.downweighted:
        print(f"down-weighted {len(result.downweighted)} measurements (whitened residual above 2× the kernel threshold):", file=out)
        for k, kind, w in result.downweighted:
            print(f"  configuration {k + 1:>5}  {kind:<10} weight {w:.3g}", file=out)
    if before is not None:
        print("", file=out)
        print(f"held-out accuracy ({before.n} configurations)   mean       RMS       max", file=out)
        width = max(11, len(nominal_label(before)) + 1)
        for label, acc in ((nominal_label(before), before), ("calibrated", after)):
            p = acc.position
            print(f"  position    {label:<{width}}" + "".join(_cell(x * 1e6, ".1f", 10) for x in (p.mean, p.rms, p.max))
                  + " µm", file=out)
        if before.orientation is not None:
            for label, acc in ((nominal_label(before), before), ("calibrated", after)):
                o = acc.orientation
                print(f"  orientation {label:<{width}}" + "".join(_cell(x * 1e6, ".1f", 10) for x in (o.mean, o.rms, o.max))
                      + " µrad", file=out)
        print(f"  position RMS improved {before.position.rms / after.position.rms:.1f}×", file=out)


def print_fit(result, out=None):
    """Goodness of fit and linearity, in words."""
    out = out or sys.stdout
    fit = result.fit
    if fit.reduced_chi2 is None:
        print(f"fit          {fit.advice}", file=out)
        return
    verdict = ("residuals agree with the stated noise" if fit.consistent else "residuals DISAGREE with the stated noise")
    p = f"p = {fit.p_value:.2g}" if fit.p_value >= 1e-16 else "p < 1e-16"
    print(f"fit          χ² {fit.chi2:.1f} for {fit.dof} degrees of freedom (reduced {fit.reduced_chi2:.3g}, "
          f"noise scale {fit.noise_scale:.3g}, {p}): {verdict}", file=out)
    if result.noise_scale_applied:
        print(f"σ            scaled by the noise scale {fit.noise_scale:.3g} (--noise-scale estimate)", file=out)
    print(f"linear       {'yes: the linearized σ can be trusted' if fit.linear else 'NO: the linearized σ cannot be trusted'}",
          file=out)
    if fit.advice:
        print(f"advice       {fit.advice}", file=out)


def print_plan(plan, out=None):
    """The ``gcal plan`` table: criterion, the plan against random configurations, each predicted σ."""
    from gcal.planning.plan import CRITERIA, RANDOM_DRAWS
    out = out or sys.stdout
    n = len(plan.rows)
    print(f"method        {plan.method}", file=out)
    print(f"robot         {plan.robot.name}", file=out)
    print(f"frame         {plan.frame}: " + ("positions and poses measured in the base frame" if plan.frame == "base"
                                              else "the instrument frame estimated with the geometry"), file=out)
    print(f"candidates    {plan.pool_size}: {plan.candidates}", file=out)
    print(f"criterion     {plan.criterion}: {CRITERIA[plan.criterion]}", file=out)
    print(f"              value {plan.indices[plan.criterion]:.6g} (parameters in units of 1 mm / 1 mrad)", file=out)
    print(f"plan          {n} configurations: greedy start, {plan.passes} exchange passes, {plan.exchanges} "
          f"exchanges ({plan.seconds:.2f} s); path {plan.path_length:.3f} m of leg travel", file=out)
    name, sigma = plan.largest
    unit, k = ("µrad", 1e6) if is_angle(name, plan.robot.architecture) else ("µm", 1e6)
    line = f"largest σ     {name} {sigma * k:.2f} {unit}"
    if plan.random_std is not None:
        line += f"; {n} random configurations of the pool: {plan.random_std * k:.2f} {unit} (median of {RANDOM_DRAWS})"
    print(line, file=out)
    if plan.equivalent_random is not None:
        print(f"equivalent    {plan.equivalent_random} random configurations of the pool give the same largest σ "
              f"({plan.equivalent_random / n:.1f}× as many)", file=out)
    elif plan.random_std is not None:
        print(f"equivalent    more random configurations than the pool holds ({plan.pool_size})", file=out)
    print("", file=out)
    print(f"{'parameter':<10}{'predicted σ':>14}", file=out)
    for name, s in zip(plan.names, plan.std):
        unit = "µrad" if is_angle(name, plan.robot.architecture) else "µm"
        print(f"{name:<10}{_cell(s * 1e6, '.2f', 9)} {unit}", file=out)


def print_montecarlo(mc, robot_name, noise, out=None, architecture: str = "ups"):
    """The Monte-Carlo table: RMS error against the predicted σ per parameter, and the NEES verdicts."""
    out = out or sys.stdout
    print(f"method {mc.method}, robot {robot_name}, {mc.trials} trials of {mc.n_configurations} configurations, "
          f"noise {noise_text(noise)}", file=out)
    print(f"{'parameter':<10}{'RMS error':>12}{'predicted σ':>14}{'ratio':>8}", file=out)
    for name, e, s in zip(mc.names, mc.rms_error, mc.predicted_std):
        unit_name = "µrad" if is_angle(name, architecture) else "µm"
        print(f"{name:<10}{_cell(e * 1e6, '.3f', 9)} {unit_name:<4}{_cell(s * 1e6, '.3f', 9)} {unit_name:<4}"
              f"{_cell(e / s, '.3f', 7)}", file=out)
    lo, hi = mc.nees_bounds
    print(f"ratio RMS error / σ: min {mc.ratio.min():.3f}, max {mc.ratio.max():.3f}", file=out)
    print(f"mean NEES {mc.mean_nees:.2f} for {len(mc.names)} parameters; 95 % interval of the mean "
          f"[{lo:.2f}, {hi:.2f}]: {'inside' if lo <= mc.mean_nees <= hi else 'OUTSIDE'}", file=out)
    lo, hi = mc.nees_bounds_999
    print(f"99.9 % interval of the mean NEES [{lo:.2f}, {hi:.2f}]: {'inside' if mc.honest else 'OUTSIDE'} "
          "(exact χ² quantiles)", file=out)
    print(f"trials with NEES inside their own 95 % χ² interval: {100 * mc.inside_fraction:.1f} %", file=out)


def gap_text(decades) -> str:
    """The rank gap as printed: one decimal below :data:`ROUNDING_GAP` decades, ``>10`` above, ``inf`` for none.

    A dropped |R_jj| is exactly zero in exact arithmetic; when the gap exceeds
    10 decades it is the rounding of the QR, whose digits differ from one BLAS
    build to another (12.2 or 12.4 for one campaign), so only the bound is shown.
    Below that the dropped values are real (a lock set locked to 1e-10 rad) and stable.
    """
    if decades is None or math.isinf(decades):
        return "inf"
    return f">{ROUNDING_GAP}" if decades > ROUNDING_GAP else f"{decades:.1f}"


ROUNDING_GAP = 10


def print_paper_table(rows, summary, out=None):
    """The paper's table as ``gcal paper`` prints it: our rank, condition number and gap beside the paper's.

    Every number printed is stable across builds (see :func:`gap_text`), so the table is the same text on any.
    """
    out = out or sys.stdout
    print(f"{'section':<8}{'method':<36}{'rank':>5}{'paper':>7}{'cond':>9}{'paper':>7}{'gap':>7}  non-identifiable",
          file=out)
    for row, ident in zip(rows, summary["rows"]):
        print(f"{row.section:<8}{ident['method']:<35} {_cell(ident['rank'], 'd', 5)}{_cell(row.rank, 'd', 7)}"
              f"{_cell(ident['condition_number'], '.0f', 9)}{_cell(row.paper_condition, '.0f', 7)}"
              f"{_cell(gap_text(ident['rank_gap_decades']), '', 7)}  "
              f"{' '.join(ident['non_identifiable']) or 'none'}", file=out)


def print_repeats(repeats) -> None:
    """One line on the repeated configurations (:class:`gcal.estimation.repeats.Repeats`), if any."""
    if repeats is None:
        return
    per = "h" if repeats.hours is not None else "row"
    verdict = "more than the stated noise" if repeats.exceeds_noise else "within the stated noise"
    print(f"repeats      {len(repeats.rows)} measurements of {len(repeats.groups)} repeated configuration(s): "
          f"spread {math.sqrt(repeats.chi2 / max(repeats.dof, 1)):.3g}× the noise ({verdict}), "
          f"{np.linalg.norm(repeats.rate) * 1e6:.3g} µm/{per}, {repeats.drift * 1e6:.3g} µm over the campaign")
