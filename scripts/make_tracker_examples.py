"""Write the tracker example of docs/laser-tracker.md: a Leica-style export and the controller's readings.

    python scripts/make_tracker_examples.py            # writes examples/tracker/
    python scripts/make_tracker_examples.py --out DIR

A simulated position campaign of the Table 1 robot (seed 7, 80 configurations),
measured by a tracker 2 m and 30° away whose points have σ from 2 to 12 µm,
written as a tracker would: millimetres to 4 decimals, ``U(95) = 2σ``,
targets ``P001…``, time stamps 30 s apart; the readings file has ``config``,
``q1 … q6`` (m) and the time each configuration was commanded.
"""
import argparse
from pathlib import Path

from gcal.model.robot import TABLE_1
from gcal.tracker_samples import leica_export, readings_csv, simulate_tracker_campaign
from gcal.io.robot_file import robot_toml

OUT = Path(__file__).resolve().parent.parent / "examples" / "tracker"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    campaign, truth = simulate_tracker_campaign(TABLE_1, 80, seed=7)
    (args.out / "leica_export.csv").write_text(leica_export(campaign, decimals=4), encoding="utf-8")
    (args.out / "readings.csv").write_text(readings_csv(campaign))
    (args.out / "truth.toml").write_text(robot_toml(truth))
    print(f"wrote {args.out}/leica_export.csv, readings.csv and truth.toml")


if __name__ == "__main__":
    main()
