"""What every gcal figure shares: the colours of identifiable and held parameters, tick sizes, number format."""
import matplotlib
import numpy as np

IDENTIFIABLE_COLOUR = "tab:blue"
NON_IDENTIFIABLE_COLOUR = "tab:red"


def tick_font(n: int) -> float:
    """A tick label size that keeps ``n`` rotated labels apart on a figure about 10 in wide."""
    return 8.0 if n <= 30 else 7.0 if n <= 45 else 6.0


MARKERS = "osD^v<>pPX*h"


def method_colour(i: int):
    """The i-th of ten distinct colours (tab10), so that each method keeps one colour."""
    return matplotlib.colormaps["tab10"](i % 10)


def short_number(x: float) -> str:
    """Three significant digits, without an exponent between 0.01 and a million."""
    if x != 0 and (abs(x) < 1e-2 or abs(x) >= 1e6):
        return f"{x:.3g}"
    return f"{x:.{max(0, 2 - int(np.floor(np.log10(abs(x)))))}f}" if x != 0 else "0"


def plain(text: str) -> str:
    """``text`` (a robot's name, say) shown as written: its ``$`` escaped, so matplotlib never reads it as math."""
    return str(text).replace("$", r"\$")


def method_and_robot(result) -> str:
    return f"{result.method}, {plain(result.nominal.name)}"
