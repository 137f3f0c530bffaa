"""Mutated printer.cfg files never give a traceback: the import (and the export of what it wrote) succeeds or
refuses with one line."""
import numpy as np
import pytest

from gcal.cli import main
from tests.conftest import ROOT

BASE = (ROOT / "examples" / "klipper" / "printer_analyzed.cfg").read_text()
ALPHABET = list("[]:=#;,.-+e 0123456789\n\t*abcxyz_") + ["#*# ", "nan", "inf", "1e400", "\x00", "é"]


def _mutate(text: str, rng) -> str:
    chars = list(text)
    for _ in range(rng.integers(1, 6)):
        kind = rng.integers(4)
        i = int(rng.integers(len(chars)))
        if kind == 0:
            chars[i] = str(rng.choice(ALPHABET))
        elif kind == 1:
            del chars[i:i + int(rng.integers(1, 40))]
        elif kind == 2:
            chars.insert(i, str(rng.choice(ALPHABET)))
        else:
            j = int(rng.integers(len(chars)))
            chars[i:i] = chars[j:j + int(rng.integers(1, 80))]
    return "".join(chars)


@pytest.mark.parametrize("seed", range(40))
def test_mutated_configurations(tmp_path, capsys, seed):
    rng = np.random.default_rng(seed)
    for k in range(5):
        cfg = tmp_path / f"printer{k}.cfg"
        cfg.write_text(_mutate(BASE, rng), encoding="utf-8", errors="surrogateescape")
        robot, campaign = tmp_path / f"r{k}.toml", tmp_path / f"c{k}.csv"
        code = main(["import", "klipper", str(cfg), "--robot-out", str(robot), "--out", str(campaign)])
        err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("gcal: warning:")]
        assert code in (0, 2), err
        if code == 2:
            assert len(err) == 1 and err[0].startswith("gcal: error: ") and not robot.exists()
        else:
            assert robot.exists() and campaign.exists() and not err
            out = tmp_path / f"k{k}.cfg"
            code = main(["export", str(robot), "--format", "klipper", "--out", str(out)])
            err = capsys.readouterr().err.splitlines()
            assert code in (0, 2, 3) and len(err) == (code != 0) and out.exists() == (code == 0), err
