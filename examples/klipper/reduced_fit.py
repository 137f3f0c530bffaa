"""Klipper's DELTA_CALIBRATE and DELTA_ANALYZE fits, by least squares with σ, on a printer.cfg's saved probe data.

    python examples/klipper/reduced_fit.py examples/klipper/printer_analyzed.cfg

Starts from the geometry the configuration holds; the 6-parameter fit uses the
saved heights, the 9-parameter fit (when the block holds distances) the
heights and distances with Klipper's weighting. σ takes the noise from the
fit's own residuals (docs/klipper.md).
"""
import sys

from gcal.estimation.klipper_fit import Observations, dof_for_noise_within, fit_reduced, klipper_weights, noise_interval
from gcal.io.klipper import read_klipper_printer
from gcal.model.klipper_delta import BASIC, EXTENDED


def show(title, fit):
    # the iteration count is left out: it depends on the build's rounding, the result does not
    scale = f", noise scale {fit.noise_scale:.3g}" if fit.dof > 0 else ""
    print(f"{title}: {fit.status}, cost {fit.cost:.6g}, {fit.dof} degrees of freedom{scale}")
    for name, value, std in zip(fit.names, fit.model.vector(fit.names), fit.std):
        print(f"  {name:13s} {value:12.6f} ± {std:.6f}")
    print(f"  Σ squared height errors {fit.height_sse:.3e} mm²")
    low, high = noise_interval(fit.dof)
    need = dof_for_noise_within(0.2) + len(fit.names)
    print(f"  the noise, so every σ, comes from {fit.dof} degree(s) of freedom: the true σ is {low:.2f} to "
          f"{high:.2f} times these (95 %); {need} measurements would bring that within 20 %")


def main(path):
    printer = read_klipper_printer(path)
    data = printer.probe
    heights = Observations(heights=data.heights, height_stable=data.height_stable)
    show("6 parameters, heights", fit_reduced(printer.delta, heights, BASIC))
    if len(data.distances):
        hs, ds = klipper_weights(len(data.heights), len(data.distances))
        both = Observations(heights=data.heights, height_stable=data.height_stable, distances=data.distances,
                            distance_stable=data.distance_stable, height_sigma=hs, distance_sigma=ds)
        show("9 parameters, heights and distances", fit_reduced(printer.delta, both, EXTENDED))


if __name__ == "__main__":
    main(sys.argv[1])
