"""Tracker exports of a simulated campaign: files as a lab's instruments would write them.

For tests and the walk-through of docs/laser-tracker.md: a position
campaign measured in a tracker's frame, each point with its own σ
(:func:`simulate_tracker_campaign`), written as a Leica-style CSV export
in millimetres (:func:`leica_export`), a SpatialAnalyzer ASCII export
(:func:`sa_export`) and the controller's readings file
(:func:`readings_csv`). The files are gcal's own, made up from the
published header layouts, not copies of anyone's data.
"""
import csv
import io
from datetime import datetime, timedelta

import numpy as np

from gcal.io.campaign import Campaign, q_columns
from gcal.model.lie import Frames
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.model.robot import Robot
from gcal.simulation.row_noise import rescale_noise
from gcal.simulation.simulator import measure
from gcal.synthetic import simulate

LEICA_HEADER = ("X  [mm]", "Y  [mm]", "Z  [mm]", "U(95)  [mm]", "U(95) X  [mm]", "U(95) Y  [mm]", "U(95) Z  [mm]",
                "Tilt  [deg]", "Q0 ", "Q1 ", "Q2 ", "Q3 ", "Image RMS  [µm]", "Target", "Temperature  [°C]",
                "Pressure  [mBar]", "Humidity  [%]", "Time Stamp", "OTG Applied", "Delete")
START = datetime(2026, 3, 10, 9, 0, 0)     # the made-up campaign's first point
STEP = 30.0                                 # s between configurations


def simulate_tracker_campaign(robot: Robot, n: int, seed: int, *, sigma_range=(2e-6, 12e-6),
                              instrument_frame: str = "2,0,0.5,0,0,30"):
    """``(campaign, true robot)``: ``n`` position rows in a tracker frame, each point with its own σ.

    The truth and the poses are those of :func:`gcal.synthetic.simulate` (the
    parameters a calibration in the tracker's frame identifies perturbed).
    Each point's σ (the same on x, y, z) is drawn log-uniformly in
    ``sigma_range`` (m), a factor of 6 by default, as one tracker campaign's
    ``U(95)`` spreads; its noise is drawn with that σ and the campaign's
    ``sigma_px sigma_py sigma_pz`` say so. Leg readings have the default noise.
    """
    sim = simulate("position", robot, n_configs=n, seed=seed, instrument_frame=instrument_frame)
    exact = measure(sim.truth, MethodSpec("position"), sim.world_R_ee, sim.world_t_ee,
                    frames=Frames(*sim.instrument_frame))
    rng = np.random.default_rng([seed, 1])
    sigma = np.exp(rng.uniform(np.log(sigma_range[0]), np.log(sigma_range[1]), n))
    sigmas = {f"sigma_p{a}": sigma for a in "xyz"}
    return rescale_noise(exact, sim.campaign, Noise(), sigmas), sim.truth


def _text(rows, header, delimiter=",") -> str:
    out = io.StringIO()
    writer = csv.writer(out, delimiter=delimiter, lineterminator="\r\n")
    writer.writerow(header)
    writer.writerows(rows)
    return out.getvalue()


def _mm(x: float, decimals: int | None) -> str:
    return repr(float(x) * 1e3) if decimals is None else f"{x * 1e3:.{decimals}f}"


def _times(n: int):
    return [START + timedelta(seconds=STEP * k + 0.043) for k in range(n)]


def leica_export(campaign: Campaign, *, decimals: int | None = None, coverage_factor: float = 2.0) -> str:
    """The Leica-style CSV of ``campaign``'s points: mm, ``U(95) = k·σ``, targets ``P001…``, one row each.

    ``decimals``: digits after the point in mm (None: every digit, so that an import gives the campaign back).
    """
    rows = []
    for k, when in enumerate(_times(campaign.n)):
        u = [coverage_factor * campaign.sigmas[f"sigma_p{a}"][k] for a in "xyz"]
        rows.append(_leica_row(campaign.position[k], u, f"P{k + 1:03d}", k, when, decimals))
    return _text(rows, LEICA_HEADER)


def _leica_row(p, u, target: str, k: int, when, decimals: int | None) -> list[str]:
    """One point of a Leica-style export: position ``p`` and ``U(95)`` per axis ``u`` (m), configuration ``k``."""
    return [*(_mm(v, decimals) for v in p), _mm(float(np.linalg.norm(u)), decimals),
            *(_mm(v, decimals) for v in u), "0.000", "", "", "", "", "", target,
            f"{20.0 + 0.01 * k:.2f}", "1013.2", "41.0", "'" + when.strftime("%d.%m.%Y %H:%M:%S.%f")[:-3], "No", ""]


def simulate_reflector_campaign(robot: Robot, n: int, seed: int, reflectors: int = 4, *,
                                sigma_range=(2e-6, 12e-6), instrument_frame: str = "2,0,0.5,0,0,30"):
    """``(campaign, true robot)``: ``n`` configurations of ``reflectors`` reflectors in a tracker frame.

    As :func:`simulate_tracker_campaign`, each point with its own σ (log-uniform
    in ``sigma_range``); reflector ``j`` is hidden at every ``(j + 2)``-th
    configuration (its cells empty), as a platform turning away hides some.
    """
    method = f"reflectors {reflectors}"
    sim = simulate(method, robot, n_configs=n, seed=seed, instrument_frame=instrument_frame)
    spec = MethodSpec("reflectors", reflectors=reflectors)
    exact = measure(sim.truth, spec, sim.world_R_ee, sim.world_t_ee, frames=Frames(*sim.instrument_frame))
    rng = np.random.default_rng([seed, 2])
    sigmas = {}
    for j in range(1, reflectors + 1):
        sigma = np.exp(rng.uniform(np.log(sigma_range[0]), np.log(sigma_range[1]), n))
        sigma[j % (j + 2)::j + 2] = np.nan
        sigmas |= {f"sigma_r{j}_p{a}": sigma for a in "xyz"}
    campaign = rescale_noise(exact, sim.campaign, Noise(), sigmas)
    hidden = ~np.isfinite(np.column_stack([sigmas[f"sigma_r{j}_p{a}"] for j in range(1, reflectors + 1)
                                           for a in "xyz"]))
    campaign.measurements["reflectors"][:, :3 * reflectors][hidden] = np.nan
    return campaign, sim.truth


def leica_reflector_export(campaign: Campaign, *, coverage_factor: float = 2.0) -> str:
    """The Leica-style CSV of a reflector campaign: one row per measured reflector, targets ``P001_R1…``, mm."""
    rows = []
    data = campaign.measurements["reflectors"].reshape(campaign.n, -1, 3)
    for k, when in enumerate(_times(campaign.n)):
        for j in np.flatnonzero(np.isfinite(data[k]).all(axis=1)) + 1:
            u = [coverage_factor * campaign.sigmas[f"sigma_r{j}_p{a}"][k] for a in "xyz"]
            rows.append(_leica_row(data[k, j - 1], u, f"P{k + 1:03d}_R{j}", k, when, None))
    return _text(rows, LEICA_HEADER)


def sa_export(campaign: Campaign, *, coverage_factor: float = 2.0) -> str:
    """A SpatialAnalyzer ASCII export of the points: mm, expanded uncertainties ``uX uY uZ``."""
    lines = ["// SpatialAnalyzer ASCII point export (simulated)", "// Units: Millimeters",
             "Collection Group Target X Y Z uX uY uZ"]
    for k in range(campaign.n):
        u = [coverage_factor * campaign.sigmas[f"sigma_p{a}"][k] for a in "xyz"]
        values = " ".join(_mm(v, None) for v in (*campaign.position[k], *u))
        lines.append(f"A::Hexapod Run1 P{k + 1:03d} {values}")
    return "\n".join(lines) + "\n"


def readings_csv(campaign: Campaign, *, with_time: bool = True) -> str:
    """The controller's file: ``config`` (1, 2, …), ``q1 … qn`` in m, and the ``time`` each was commanded."""
    header = ["config", *q_columns(campaign.n_legs)] + (["time"] if with_time else [])
    rows = []
    for k, when in enumerate(_times(campaign.n)):
        stamp = [(when - timedelta(seconds=0.5)).isoformat(timespec="milliseconds")] if with_time else []
        rows.append([str(k + 1), *(repr(float(v)) for v in campaign.q[k]), *stamp])
    return _text(rows, header)
