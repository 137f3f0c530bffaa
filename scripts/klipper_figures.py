"""Regenerate the figures of docs/klipper.md from Klipper's test printer (examples/klipper/printer_analyzed.cfg).

    python scripts/klipper_figures.py            # writes docs/klipper_*.png
    python scripts/klipper_figures.py --out DIR

``klipper_noise.png``: how well a fit's own noise estimate, and so every σ,
knows the noise, against the number of probe points (the 95 % interval of
true σ over the fit's, from the χ² law), for Klipper's 6 and 9 parameters.
``klipper_combinations.png``: the σ of every combination of the parameters
(SVD of the whitened Jacobian, 10 µm probe noise) that the test printer's
7 heights, and its heights and 12 distances, determine; undetermined ones at
the top.
"""
import argparse
import sys
import tempfile
from pathlib import Path

from gcal.cli import main as gcal_main
from gcal.estimation.klipper_gauge import gauge_data, reduced_model, weights
from gcal.estimation.klipper_identify import identifiability
from gcal.io.delta_campaign import read_delta_campaign
from gcal.io.delta_files import read_delta_robot
from gcal.model.klipper_delta import BASIC, EXTENDED
from gcal.report.klipper_plots import gauge_figures

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "examples" / "klipper" / "printer_analyzed.cfg"
PROBE_SIGMA = 1e-5      # m, for the combinations figure


def combinations(robot_file: Path, campaign_file: Path) -> list:
    """The figure's three cases on the test printer, with a probe σ of :data:`PROBE_SIGMA`."""
    robot = read_delta_robot(robot_file)
    model, data = reduced_model(robot, str(robot_file)), gauge_data(read_delta_campaign(campaign_file))
    cases = []
    for label, names, with_d in (("6 parameters,\n7 heights", BASIC, False),
                                 ("9 parameters,\n7 heights", EXTENDED, False),
                                 ("9 parameters,\n7 heights + 12 distances", EXTENDED, True)):
        w = weights(data, PROBE_SIGMA, None, "klipper-extended" if with_d else "klipper-basic")
        a = identifiability(model, data.observations(w.height, w.distance, with_d), names)
        cases.append((label, a.sigmas, len(a.undetermined)))
    return cases


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs", help="directory to write into (default docs/)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        robot, campaign = Path(tmp) / "printer.toml", Path(tmp) / "probes.csv"
        if gcal_main(["import", "klipper", str(CONFIG), "--robot-out", str(robot), "--out", str(campaign)]) != 0:
            return 1
        gauge_figures(args.out, (7, len(BASIC)), combinations(robot, campaign),
                      "What Klipper's test printer's data determine (probe σ 10 µm)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
