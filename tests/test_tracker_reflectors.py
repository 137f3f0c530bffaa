"""``gcal import tracker --reflector-pattern``: several reflectors per configuration, from export to estimate."""
import csv
import io
from dataclasses import replace

import numpy as np
import pytest

from gcal.api import calibrate
from gcal.io.campaign import read_campaign
from gcal.model.robot import TABLE_1
from gcal.tracker_samples import leica_reflector_export, readings_csv, simulate_reflector_campaign
from tests.conftest import assert_one_line_error
from tests.tolerances import rounding

PATTERN = r"_R(\d+)$"


@pytest.fixture(scope="module")
def measured():
    return simulate_reflector_campaign(TABLE_1, 40, 3)


def _files(tmp_path, campaign, rows=None):
    text = leica_reflector_export(campaign)
    if rows is not None:
        table = list(csv.reader(io.StringIO(text)))
        out = io.StringIO()
        csv.writer(out, lineterminator="\r\n").writerows(rows(table))
        text = out.getvalue()
    (tmp_path / "leica.csv").write_text(text, encoding="utf-8")
    (tmp_path / "readings.csv").write_text(readings_csv(campaign))
    return ("import", "tracker", "--points", tmp_path / "leica.csv", "--readings", tmp_path / "readings.csv",
            "--out", tmp_path / "c.csv")


def test_a_four_reflector_leica_export_calibrates_to_the_estimate_of_the_campaign_itself(cli, tmp_path, measured):
    """mm and U(95) = 2σ per point, one row per seen reflector (some hidden): the same estimate to 1e-9.

    The import's readings differ from the original's by the rounding of ×1000 and ÷1000; both fits take
    the same path, so the estimates differ by that rounding times the whitened system's condition.
    """
    campaign, _ = measured
    assert (~np.isfinite(campaign.measurements["reflectors"][:, :12])).any()      # some reflectors hidden
    code, printed, err = cli(*_files(tmp_path, campaign), "--reflector-pattern", PATTERN)
    assert code == 0, err
    assert "paired by configuration id" in printed and "method reflectors" in printed
    imported = read_campaign(tmp_path / "c.csv")
    assert imported.extra["target"][:2] == ["P001_R1 P001_R2 P001_R3 P001_R4", "P002_R2 P002_R3 P002_R4"]
    a, b = campaign.measurements["reflectors"], imported.measurements["reflectors"]
    np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))
    np.testing.assert_allclose(b, a, rtol=rounding(1.0), atol=0)   # ×1000, shortest decimal, ÷1000
    for name, sigma in campaign.sigmas.items():
        np.testing.assert_allclose(imported.sigmas[name], sigma, rtol=rounding(1.0))
    direct, via = calibrate(campaign), calibrate(imported)
    assert direct.result.status == via.result.status == "converged" and direct.result.rank == 36 + 12
    a, b = direct.result.estimate, via.result.estimate
    assert np.linalg.norm(a - b) <= 1e-9 * np.linalg.norm(a)
    plain = calibrate(replace(imported, sigmas={}))        # the per-point σ are used
    assert np.linalg.norm(plain.result.estimate - a) > 1e3 * np.linalg.norm(a - b)


def _rename(k, name):
    def rows(table):
        table[k][table[0].index("Target")] = name
        return table
    return rows


@pytest.mark.parametrize("rows, flags, words", [
    (_rename(2, "P001_R1"), (), ("leica.csv row 1", "leica.csv row 2", "two points of reflector r1")),
    (_rename(3, "P001"), (), ("leica.csv row 3", "'P001' names no reflector")),
    (_rename(3, "P001_R13"), (), ("row 3", "names no reflector 1 … 12")),
    (None, ("--join", "order"), ("row order",)),
    (lambda t: [r for r in t if "P002_" not in r[t[0].index("Target")]], (), ("readings.csv row 2", "no point")),
    (lambda t: [r for r in t if "_R4" not in r[-7] and "_R3" not in r[-7]], (), ("r1, r2", "at least 3")),
    (None, ("--reflector-pattern", "R+"), ("--reflector-pattern", "group")),
])
def test_several_reflectors_refuse_every_ambiguous_pairing_with_one_line(cli, tmp_path, measured, rows, flags, words):
    argv = _files(tmp_path, measured[0], rows)
    flags = flags if "--reflector-pattern" in flags else ("--reflector-pattern", PATTERN) + flags
    code, _, err = cli(*argv, *flags)
    assert_one_line_error(code, err, *words)
    assert not (tmp_path / "c.csv").exists()
