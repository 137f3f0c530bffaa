"""Klipper's own test printer (its test/klippy/delta_calibrate.cfg and .test): numbers, which are facts.

The 7 probe points are stable positions (steps since each endstop) with
heights 0; the step distance is rotation_distance 0.32 mm over 200 full
steps × 16 microsteps. The commented values of the config are the nominal
printer; its SAVE_CONFIG block holds Klipper's 9-parameter result of
DELTA_ANALYZE on those heights and the distances below.
"""
import numpy as np

from gcal.model.klipper_delta import KlipperDelta

STEP = 0.32 / (200 * 16)
STABLE = np.array([
    [2970499.999, 2970499.999, 2970499.999],
    [3163266.999, 3163266.999, 2727853.999],
    [2869315.999, 3303154.999, 2869315.999],
    [2749008.999, 3138330.999, 3138330.999],
    [2885497.999, 2885497.999, 3218746.999],
    [3114555.999, 2771134.999, 3114555.999],
    [3260109.999, 2876968.999, 2876968.999],
])
HEIGHTS = np.zeros(7)
NOMINAL = KlipperDelta(174.75, (210.0, 330.0, 90.0), (333.0, 333.0, 333.0), (297.05, 297.05, 297.05), (STEP,) * 3)
SAVED = KlipperDelta(174.750004, (210.000032, 329.999997, 90.0), (333.000032, 332.999811, 333.000181),
                     (297.049970, 297.050132, 297.049900), (STEP,) * 3)
# DELTA_ANALYZE's readings in the test: CENTER_DISTS, CENTER_PILLAR_WIDTHS, OUTER_DISTS, OUTER_PILLAR_WIDTHS, SCALE
ANALYZE = {"center_dists": [74.0] * 6, "center_pillar_widths": [9.0] * 3, "outer_dists": [74.0] * 6,
           "outer_pillar_widths": [9.0] * 6, "scale": 1.0}
SAVED_DECIMALS = 5e-7       # SAVE_CONFIG writes six decimals
