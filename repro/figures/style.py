"""The look of the paper's figures: colours, fonts, panel letters, footers, missing panels, saving.

Colours follow the paper: embodied models in blue shades, vision-only models in red shades (Fig. 2a,b,e),
numerosity 1-10 from purple to yellow (viridis, Fig. 2d, 4c, 5h-k). Every figure carries a footer naming the
runs it was drawn from; a panel whose runs are missing says why (`missing_panel`) instead of failing.
"""

from __future__ import annotations

import dataclasses
import math
import textwrap
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; never a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.colors import Colormap, to_hex  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

# The rows, their order, labels and colours come from the one catalogue (re-exported for the panel modules):
# embodied rows in blue shades, vision-only rows in red shades, pretrained darker (repro.experiments.ROWS).
from repro.experiments import (  # noqa: E402, F401
    CURRICULUM_LABELS,
    KIND_LABELS,
    ROW_ORDER,
    ROWS,
    row_colour,
    row_label,
)

DPI_PNG = 150
COUNTS = tuple(range(1, 11))
COUNT_CMAP = "viridis"  # numerosity 1 (purple) -> 10 (yellow), as the paper

_BLUES = plt.get_cmap("Blues")
_REDS = plt.get_cmap("Reds")

PAPER_MARKER = {"marker": "_", "color": "black", "markersize": 14, "markeredgewidth": 2.0, "zorder": 5}


def pct(fraction: float) -> str:
    return f"{round(100 * fraction)}%"


def shades(family: str, n: int, low: float = 0.35, high: float = 1.0) -> list[str]:
    """``n`` shades light -> dark: ``family`` "embodied" (blues) or "vision" (reds), e.g. per numerosity."""
    cmap = _BLUES if family == "embodied" else _REDS
    return [to_hex(cmap(v)) for v in np.linspace(low, high, max(n, 1))]


def count_colours(counts: Iterable[int], cmap: str | Colormap = COUNT_CMAP) -> list[tuple]:
    """Colour of each numerosity on a fixed 1..10 scale (purple -> yellow), whatever counts are present."""
    cm = plt.get_cmap(cmap) if isinstance(cmap, str) else cmap
    return [cm((int(n) - 1) / 9.0) for n in counts]


def apply_style() -> None:
    """Readable defaults for every figure of the stage."""
    plt.rcParams.update(
        {
            "font.size": 9,
            "axes.titlesize": 9.5,
            "axes.labelsize": 9,
            "xtick.labelsize": 8,
            "ytick.labelsize": 8,
            "legend.fontsize": 7.5,
            "legend.frameon": False,
            "axes.spines.top": False,
            "axes.spines.right": False,
            "figure.dpi": 100,
            "savefig.dpi": DPI_PNG,
            "pdf.fonttype": 42,
            "image.cmap": COUNT_CMAP,
        }
    )


def new_figure(width_in: float, height_in: float, footer_lines: int = 2) -> Figure:
    """A constrained-layout figure that leaves room at the bottom for the footer."""
    apply_style()
    fig = plt.figure(figsize=(width_in, height_in), layout="constrained")
    bottom = min(0.25, (0.16 * footer_lines + 0.1) / height_in)
    fig.get_layout_engine().set(rect=(0.0, bottom, 1.0, 1.0 - bottom))
    return fig


def panel_letter(ax: Axes, letter: str, dx: float = -0.02, dy: float = 1.02) -> None:
    """Bold panel letter at the axes' top-left corner, as the paper's "a," "b," ..."""
    ax.text(dx, dy, letter, transform=ax.transAxes, fontsize=12, fontweight="bold", va="bottom", ha="right")


def missing_panel(ax: Axes, message: str, title: str | None = None, title_size: float = 8.0) -> None:
    """Draw a blank panel that says why it is empty (e.g. "no finished E9 runs (...)")."""
    for spine in ax.spines.values():
        spine.set_visible(True)
        spine.set_color("#bbbbbb")
        spine.set_linestyle((0, (4, 3)))
    # tick_params, not set_xticks([]): the latter would also clear the ticks of axes shared with this one
    ax.tick_params(which="both", bottom=False, left=False, labelbottom=False, labelleft=False)
    ax.set_xlabel("")
    ax.set_ylabel("")
    if hasattr(ax, "set_zticks"):  # 3-D axes
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_zticks([])
    wrapped = "\n".join(textwrap.wrap(message, width=max(18, int(ax.bbox.width / 6.5))))
    write = ax.text2D if hasattr(ax, "text2D") else ax.text  # 3-D axes place 2-D text with text2D
    write(0.5, 0.5, wrapped, transform=ax.transAxes, ha="center", va="center", fontsize=8, color="#666666")
    if title:
        ax.set_title(title, fontsize=title_size)


def integer_ticks(ax: Axes, axis: str = "x") -> None:
    """Whole-number ticks (epochs, counts) on one axis."""
    from matplotlib.ticker import MaxNLocator

    (ax.xaxis if axis == "x" else ax.yaxis).set_major_locator(MaxNLocator(integer=True))


def suptitle(fig: Any, text: str, fontsize: float = 10.0, **kwargs: Any) -> None:
    """A (sub)figure title wrapped to the (sub)figure's width, so narrow figures do not cut it off."""
    width_in = fig.get_figwidth() if hasattr(fig, "get_figwidth") else fig.figure.get_figwidth()
    if not isinstance(fig, Figure):  # a SubFigure: its share of the parent's width
        width_in *= fig.bbox.width / fig.figure.bbox.width
    chars = max(30, int(width_in * 72 / (fontsize * 0.56)))
    wrapped = "\n".join("\n".join(textwrap.wrap(line, chars)) or line for line in text.split("\n"))
    fig.suptitle(wrapped, fontsize=fontsize, **kwargs)


def footer(fig: Figure, text: str) -> None:
    """Small grey text at the bottom: which runs, profile, epochs, image size the figure was drawn from."""
    width_chars = int(fig.get_figwidth() * 15)
    wrapped = "\n".join(textwrap.wrap(text, width=width_chars))
    fig.text(0.005, 0.004, wrapped, ha="left", va="bottom", fontsize=6.5, color="#555555")


def save_figure(fig: Figure, out_dir: Path, name: str) -> dict[str, Path]:
    """``<name>.png`` and ``<name>.pdf`` in ``out_dir``; closes the figure."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"png": out_dir / f"{name}.png", "pdf": out_dir / f"{name}.pdf"}
    fig.savefig(paths["png"], dpi=DPI_PNG)
    fig.savefig(paths["pdf"])
    plt.close(fig)
    return paths


@dataclasses.dataclass
class PanelStatus:
    """What a panel shows: "ok", "partial" (some of its runs missing), "missing" (none) or "failed" (an error,
    drawn as a missing panel so the other panels still appear). ``message`` says which runs and why."""

    status: str
    message: str = ""
    file: str = ""

    def to_dict(self) -> dict[str, str]:
        return dataclasses.asdict(self)


def nan_to_none(x: float) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else x
