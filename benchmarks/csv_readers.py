"""Which CSV library reads gcal's campaign files: read time of one file and import time, for each one installed.

``python -m benchmarks.csv_readers [--configs 100000]``

A position campaign of ``--configs`` rows (:func:`benchmarks.common.make_case`)
is written once; then each library reads it, every column as text (what
gcal's checks need: the cells as written, to name a bad one) and every
column as float64, best of five. The import time is the wall time of
``import LIBRARY`` in a fresh process that has already imported numpy and
gtsam (what every gcal command has loaded by then), best of five. Libraries
that are not installed are skipped: install polars or pandas beside gcal
(e.g. ``pip install --target DIR polars pandas`` and ``PYTHONPATH=DIR``) to
compare them too.
"""
import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
from pathlib import Path

IMPORTS = {"pyarrow": "import pyarrow, pyarrow.csv, pyarrow.compute", "polars": "import polars",
           "pandas": "import pandas"}
ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1")


def import_seconds(statement: str, repeats: int = 5) -> float:
    """Best wall time of ``statement`` after numpy and gtsam, in fresh processes."""
    code = ("import time, numpy, gtsam; t = time.perf_counter(); " + statement
            + "; print(time.perf_counter() - t)")
    return min(float(subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True,
                                    check=True).stdout) for _ in range(repeats))


def readers(path: Path, names: list[str]) -> dict:
    """``{library: (read as text, read as float64)}`` callables."""
    import numpy as np
    out = {}
    if "pyarrow" in names:
        import pyarrow as pa
        import pyarrow.csv as pcsv
        as_text = pcsv.ConvertOptions(column_types={n: pa.string() for n in names_in(path)})
        out["pyarrow"] = (lambda: pcsv.read_csv(path, convert_options=as_text),
                          lambda: np.column_stack(pcsv.read_csv(path).columns))
    if "polars" in names:
        import polars as pl
        out["polars"] = (lambda: pl.read_csv(path, infer_schema=False), lambda: pl.read_csv(path).to_numpy())
    if "pandas" in names:
        import pandas as pd
        out["pandas"] = (lambda: pd.read_csv(path, engine="c", dtype=str, keep_default_na=False),
                         lambda: pd.read_csv(path, engine="c").to_numpy())
    out["numpy.loadtxt"] = (None, lambda: np.loadtxt(path, delimiter=",", skiprows=1))
    return out


def names_in(path: Path) -> list[str]:
    with open(path) as f:
        return f.readline().strip().split(",")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", type=int, default=100_000)
    args = ap.parse_args(argv)
    from benchmarks.common import make_case
    from benchmarks.parts import best
    from gcal.io.campaign import write_campaign
    installed = [name for name in IMPORTS if importlib.util.find_spec(name) is not None]
    with tempfile.TemporaryDirectory(prefix="gcal-csv-") as tmp:
        path = Path(tmp) / "campaign.csv"
        write_campaign(make_case("position", args.configs).problem.campaign, path)
        print(f"| library | version | import after numpy, gtsam | read {args.configs} rows as text "
              f"| as float64 | 1-minute load |\n|---|---|---|---|---|---|")
        for name, (as_text, as_float) in readers(path, installed).items():
            module = name.split(".")[0]
            version = sys.modules[module].__version__
            imported = f"{import_seconds(IMPORTS[name]):.3f} s" if name in IMPORTS else "—"
            text_s = f"{best(as_text, 5):.3f} s" if as_text else "—"
            print(f"| {name} | {version} | {imported} | {text_s} | {best(as_float, 5):.3f} s | "
                  f"{os.getloadavg()[0]:.2f} |", flush=True)


if __name__ == "__main__":
    main()
