"""Drawing helpers for maps and triangulations (matplotlib, imported lazily, Agg canvas, no pyplot).

Other plots build on these: ``fig, ax = workspace_figure(ws)`` (or ``workspace_panels(ws, n)``), then
``draw_triangulation(ax, tri)``, ``draw_workspace(ax, ws)`` and their own layers, a legend from
``map_legend_handles(ws)``, then ``save_figure(fig, path)``. Coordinates are metres; every figure has
axis labels, a title and a legend.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .atomic import atomic_path
from .errors import BmdpError
from .triangulation import Triangulation
from .workspace import Workspace

__all__ = [
    "workspace_figure",
    "workspace_panels",
    "draw_workspace",
    "draw_triangulation",
    "map_legend_handles",
    "add_legend",
    "save_figure",
    "image_path",
    "plot_workspace",
    "FIGURE_FORMATS",
    "OBSTACLE_COLOR",
    "REGION_COLOR",
    "REGION_EDGE",
    "OUTSIDE_COLOR",
]

OBSTACLE_COLOR = "0.45"
REGION_COLOR = "tab:orange"
REGION_EDGE = "tab:red"
OUTSIDE_COLOR = "0.88"
#: Image formats the figures are written in (the suffix of the path chooses).
FIGURE_FORMATS: tuple[str, ...] = ("png", "svg")


def _frame(ax: Any, ws: Workspace) -> None:
    x0, y0, x1, y1 = ws.bounds.bounds
    pad = 0.02 * max(x1 - x0, y1 - y0)
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def workspace_panels(ws: Workspace, panels: int = 1, *, width: float = 6.0,
                     extra_height: float = 0.0) -> tuple[Any, list[Any]]:
    """A new Figure on an Agg canvas with ``panels`` axes side by side, each framing the workspace
    bounds with equal aspect and axis labels in metres; ``width`` is per panel (inches) and
    ``extra_height`` (inches) leaves room for titles and legends."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    x0, y0, x1, y1 = ws.bounds.bounds
    height = width * (y1 - y0) / (x1 - x0)
    fig = Figure(figsize=(width * panels, max(1.5, height) + extra_height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = list(np.atleast_1d(fig.subplots(1, panels, sharex=True, sharey=True)))
    for ax in axes:
        _frame(ax, ws)
    return fig, axes


def workspace_figure(ws: Workspace, *, width: float = 6.0, extra_height: float = 0.0) -> tuple[Any, Any]:
    """A new (Figure, Axes) on an Agg canvas framing the workspace bounds with equal aspect, axis
    labels in metres and the workspace's name as title."""
    fig, (ax,) = workspace_panels(ws, 1, width=width, extra_height=extra_height)
    ax.set_title(ws.name)
    return fig, ax


def _patch(poly, **kwargs):
    from matplotlib.patches import Polygon as PolygonPatch

    return PolygonPatch(np.asarray(poly.exterior.coords), closed=True, **kwargs)


def draw_workspace(ax: Any, ws: Workspace, *, names: bool = True, start: bool = True, tint: bool = True,
                   background: bool = True, zorder: float = 2) -> None:
    """Draw the outside of the bounds (light grey), the bounds outline, obstacles (grey), regions
    (outlined, shaded when ``tint``, with their names on a white box) and the start (star). With
    ``background=False`` the free space is left as drawn before (e.g. a value map)."""
    ax.set_facecolor(OUTSIDE_COLOR)
    if background:
        ax.add_patch(_patch(ws.bounds, facecolor="white", edgecolor="none", zorder=0))
    ax.add_patch(_patch(ws.bounds, fill=False, edgecolor="black", linewidth=1.2, zorder=zorder + 1))
    for poly in ws.obstacles:
        ax.add_patch(_patch(poly, facecolor=OBSTACLE_COLOR, edgecolor="black", linewidth=0.8, zorder=zorder))
    for name, poly in ws.regions.items():
        if tint:
            ax.add_patch(_patch(poly, facecolor=REGION_COLOR, alpha=0.45, edgecolor=REGION_EDGE, linewidth=0.8,
                                zorder=zorder))
        else:
            ax.add_patch(_patch(poly, fill=False, edgecolor=REGION_EDGE, linewidth=1.6, zorder=zorder + 1))
        if names:
            x, y = poly.representative_point().coords[0]
            ax.text(x, y, name, ha="center", va="center", fontsize=8, fontweight="bold", zorder=zorder + 6,
                    bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none", "alpha": 0.8})
    if start:
        ax.plot(*ws.start, marker="*", markersize=15, color="gold", markeredgecolor="black", markeredgewidth=1.5,
                zorder=zorder + 7)


def map_legend_handles(ws: Workspace, *, tint: bool = True) -> list[Any]:
    """Legend entries for what :func:`draw_workspace` draws: obstacles, regions, the start."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = []
    if ws.obstacles:
        handles.append(Patch(facecolor=OBSTACLE_COLOR, edgecolor="black", label="obstacle"))
    if ws.regions:
        if tint:
            handles.append(Patch(facecolor=REGION_COLOR, alpha=0.45, edgecolor=REGION_EDGE, label="labelled region"))
        else:
            handles.append(Patch(fill=False, edgecolor=REGION_EDGE, linewidth=1.6, label="labelled region"))
    handles.append(Line2D([], [], linestyle="none", marker="*", markersize=12, color="gold",
                          markeredgecolor="black", label=f"start ({ws.start[0]:g}, {ws.start[1]:g})"))
    return handles


def add_legend(fig: Any, handles: Sequence[Any], *, columns: int | None = None, title_lines: int = 1) -> Any:
    """A legend below the axes of ``fig`` (outside the map, so it hides nothing); the figure grows by
    the legend's rows and ``title_lines`` lines of title."""
    ncol = columns or min(len(handles), 4)
    rows = -(-len(handles) // ncol)
    width, height = fig.get_size_inches()
    fig.set_size_inches(width, height + 0.5 + 0.2 * rows + 0.2 * title_lines)
    return fig.legend(handles=list(handles), loc="outside lower center", ncol=ncol, fontsize=8, frameon=False)


def draw_triangulation(ax: Any, tri: Triangulation, *, color: str = "0.6", linewidth: float = 0.4) -> None:
    """Draw the triangle edges."""
    import matplotlib.tri as mtri

    mesh = mtri.Triangulation(tri.vertices[:, 0], tri.vertices[:, 1], tri.triangles)
    ax.triplot(mesh, color=color, linewidth=linewidth, zorder=1)


def image_path(path: str | Path) -> Path:
    """``path`` with ``.png`` added when it has no suffix; a :class:`BmdpError` when matplotlib
    cannot write the format of its suffix."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
    except ModuleNotFoundError:
        raise BmdpError("drawing figures needs matplotlib: pip install 'bmdp_mc[plot]'") from None
    path = Path(path)
    if not path.suffix:
        path = path.with_name(path.name + ".png")
    supported = FigureCanvasAgg.get_supported_filetypes()
    if path.suffix.lower().lstrip(".") not in supported:
        raise BmdpError(f"{path}: unsupported image format {path.suffix!r}; supported: {', '.join(sorted(supported))}")
    return path


def save_figure(fig: Any, path: str | Path, *, dpi: int = 150) -> Path:
    """Write the figure in the format of the suffix (PNG, SVG with its text kept as text and without a
    date, so that the same figure gives the same file, or any other format matplotlib writes; no
    suffix: ``.png`` is added) and return the path written."""
    import matplotlib

    path = image_path(path)
    fmt = path.suffix.lower().lstrip(".")
    metadata = {"Date": None} if fmt == "svg" else None
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "bmdp_mc"}), atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=fmt, metadata=metadata)
    return path


def plot_workspace(ws: Workspace, tri: Triangulation | None = None, path: str | Path | None = None) -> Any:
    """The map with its triangulation (if given); written to ``path`` when given (see
    :func:`save_figure`). Returns the Figure."""
    from matplotlib.lines import Line2D

    fig, ax = workspace_figure(ws)
    handles = map_legend_handles(ws)
    if tri is not None:
        draw_triangulation(ax, tri)
        ax.set_title(f"{ws.name}: {tri.num_triangles} triangles")
        handles.append(Line2D([], [], color="0.6", linewidth=0.8, label="triangle edge"))
    draw_workspace(ax, ws)
    add_legend(fig, handles)
    if path is not None:
        save_figure(fig, path)
    return fig
