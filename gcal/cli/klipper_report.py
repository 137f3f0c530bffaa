"""The printout of ``gcal identify --model klipper-*`` (docs/klipper.md, section 5)."""
import numpy as np

from gcal.estimation.klipper_identify import BED_TILT, GaugeReport, describe

TILT_TERMS = 3


def print_identify(report: GaugeReport, data_path: str) -> None:
    print(f"identify --model {report.model}: Klipper's {len(report.names)} parameters on the campaign {data_path}; "
          f"height σ {report.noise_mm:.3g} mm ({report.noise_source})")
    for label, a in report.analyses:
        counts = f"{a.n_heights} heights" + (f" and {a.n_distances} distances" if a.n_distances else "")
        print(f"\n{label} ({counts}): rank {a.rank} of {len(a.names)}")
        shown = [f"{n} {s:.3g} {'°' if n.startswith('angle') else 'mm'}" for n, s in zip(a.names, a.std)
                 if np.isfinite(s)]
        print(f"  σ: {', '.join(shown) if shown else 'no parameter is determined on its own'}")
        for c in a.undetermined:
            print(f"  not determined: {describe(c, a.names)}")
        for c in a.weak:
            print(f"  weak: σ {c.sigma:.3g} mm along {describe(c, a.names)}")
        for axis, (absorbed, step, left) in a.tilt.items():
            order = np.argsort(-np.abs(step * a.arc))[:TILT_TERMS]
            moved = ", ".join(f"{a.names[k]} {step[k]:+.3g} {'°' if a.names[k].startswith('angle') else 'mm'}"
                              for k in order)
            print(f"  a bed tilted {BED_TILT * 1e3:g} mm per m along {axis}: {100 * absorbed:.0f} % taken up as "
                  f"{moved}; {left * 1e3:.2f} µm RMS left at the points")
    print("\ncombinations: unit vectors, angles as mm of arc at the tower radius. Effector tilt (unequal rods of a "
          "parallelogram) is no parameter of Klipper's model: the fit spreads it over the parameters above; "
          "gcal export --format klipper on a full robot file states the bed-height error it leaves.")
