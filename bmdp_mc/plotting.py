"""Drawing helpers for maps and triangulations (matplotlib, imported lazily, Agg canvas, no pyplot).

Other plots build on these: ``fig, ax = workspace_figure(ws)``, then ``draw_triangulation(ax, tri)``,
``draw_workspace(ax, ws)`` and their own layers, then ``save_figure(fig, path)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_path
from .errors import UsageError
from .triangulation import Triangulation
from .workspace import Workspace

__all__ = [
    "workspace_figure",
    "draw_workspace",
    "draw_triangulation",
    "save_figure",
    "image_format",
    "plot_workspace",
    "OBSTACLE_COLOR",
    "REGION_COLOR",
    "OUTSIDE_COLOR",
]

OBSTACLE_COLOR = "0.45"
REGION_COLOR = "tab:orange"
OUTSIDE_COLOR = "0.88"


def workspace_figure(ws: Workspace, *, width: float = 6.0) -> tuple[Any, Any]:
    """A new (Figure, Axes) on an Agg canvas framing the workspace bounds with equal aspect."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    x0, y0, x1, y1 = ws.bounds.bounds
    pad = 0.02 * max(x1 - x0, y1 - y0)
    height = width * (y1 - y0 + 2 * pad) / (x1 - x0 + 2 * pad)
    fig = Figure(figsize=(width, max(1.5, height)), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_title(ws.name)
    return fig, ax


def _patch(poly, **kwargs):
    from matplotlib.patches import Polygon as PolygonPatch

    return PolygonPatch(np.asarray(poly.exterior.coords), closed=True, **kwargs)


def draw_workspace(ax: Any, ws: Workspace, *, names: bool = True, start: bool = True, zorder: float = 2) -> None:
    """Draw the outside of the bounds (light grey), the bounds outline, obstacles (grey), regions (shaded, with their names) and the start (star)."""
    ax.set_facecolor(OUTSIDE_COLOR)
    ax.add_patch(_patch(ws.bounds, facecolor="white", edgecolor="none", zorder=0))
    ax.add_patch(_patch(ws.bounds, fill=False, edgecolor="black", linewidth=1.2, zorder=zorder + 1))
    for poly in ws.obstacles:
        ax.add_patch(_patch(poly, facecolor=OBSTACLE_COLOR, edgecolor="black", linewidth=0.8, zorder=zorder))
    for name, poly in ws.regions.items():
        ax.add_patch(
            _patch(poly, facecolor=REGION_COLOR, alpha=0.45, edgecolor="tab:red", linewidth=0.8, zorder=zorder)
        )
        if names:
            x, y = poly.representative_point().coords[0]
            ax.text(x, y, name, ha="center", va="center", fontsize=9, fontweight="bold", zorder=zorder + 2)
    if start:
        ax.plot(*ws.start, marker="*", markersize=14, color="gold", markeredgecolor="black", zorder=zorder + 3)


def draw_triangulation(ax: Any, tri: Triangulation, *, color: str = "0.6", linewidth: float = 0.4) -> None:
    """Draw the triangle edges."""
    import matplotlib.tri as mtri

    mesh = mtri.Triangulation(tri.vertices[:, 0], tri.vertices[:, 1], tri.triangles)
    ax.triplot(mesh, color=color, linewidth=linewidth, zorder=1)


def image_format(path: str | Path) -> str:
    """The image format named by ``path``'s suffix (``png`` when it has none); a suffix matplotlib
    cannot write raises :class:`~bmdp_mc.errors.UsageError` naming the formats it can."""
    from matplotlib.backend_bases import FigureCanvasBase

    suffix = Path(path).suffix.lower().lstrip(".") or "png"
    known = FigureCanvasBase.get_supported_filetypes()
    if suffix not in known:
        raise UsageError(f"{path}: cannot write images of type {suffix!r}; use one of: {', '.join(sorted(known))}")
    return suffix


def save_figure(fig: Any, path: str | Path, *, dpi: int = 150) -> Path:
    """Write the figure (atomically) as PNG or the format of the suffix, and return the path."""
    path = Path(path)
    fmt = image_format(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=fmt)
    return path


def plot_workspace(ws: Workspace, tri: Triangulation | None = None, path: str | Path | None = None) -> Any:
    """The map with its triangulation (if given); written to ``path`` when given. Returns the Figure."""
    fig, ax = workspace_figure(ws)
    if tri is not None:
        draw_triangulation(ax, tri)
        ax.set_title(f"{ws.name}: {tri.num_triangles} triangles")
    draw_workspace(ax, ws)
    if path is not None:
        save_figure(fig, path)
    return fig
