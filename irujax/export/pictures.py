"""Pictures: the BEV intensity image with the map drawn on it, and the map in a camera image.

Colours are the paper's (``irujax.types.CLASS_COLORS_RGB``): dividers green, stop lines
yellow, crossings blue (outline, with a translucent fill). PNG bytes are deterministic for the
same input (matplotlib's Agg backend with the ``Software`` metadata removed; Pillow writes no
timestamps).

``render_bev`` lays the picture out in whole pixels (``BevLayout``), so that a map point's
pixel is known without matplotlib: the sensor's x axis (forward, into the intersection) points
**up**, y (left) points left, the sensor is below the picture. Up is *not* north: the sensor
frame is not aligned with the compass (a world-frame picture would need ``T_world_lidar``); the
picture says so in its axis labels.
"""

import dataclasses
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from irujax import atomic
from irujax.types import (
    CLASS_COLORS_RGB,
    CLASS_NAMES,
    FRAME_LIDAR,
    MAP_CLASSES,
    Calibration,
    GridSpec,
    VectorMap,
)

ArrayIn = ArrayLike | Sequence[Any] | float | int
"""Array-like input (what ``np.asarray`` takes; tuples and scalars included)."""


@dataclasses.dataclass(frozen=True)
class BevLayout:
    """Pixel geometry of a ``render_bev`` picture.

    Panel ``k`` (0 = prediction, 1 = ground truth) shows the grid with ``px_per_m`` pixels per
    metre; its top-left corner is at ``(left + k * (panel_width + gap), top)`` pixels, rows
    counted from the top of the PNG. ``pixel(k, x, y)`` gives the (column, row) of a point.
    """

    grid: GridSpec
    panels: int
    px_per_m: float
    left: int = 80
    right: int = 20
    top: int = 56
    bottom: int = 56
    gap: int = 70
    dpi: int = 100

    @property
    def panel_width(self) -> int:
        """Panel width in pixels (the grid's y extent)."""
        return int(round(self.grid.ny * self.grid.cell * self.px_per_m))

    @property
    def panel_height(self) -> int:
        """Panel height in pixels (the grid's x extent)."""
        return int(round(self.grid.nx * self.grid.cell * self.px_per_m))

    @property
    def width(self) -> int:
        """Picture width in pixels."""
        return (
            self.left + self.panels * self.panel_width + (self.panels - 1) * self.gap + self.right
        )

    @property
    def height(self) -> int:
        """Picture height in pixels."""
        return self.top + self.panel_height + self.bottom

    def pixel(self, panel: int, x: ArrayIn, y: ArrayIn) -> tuple[np.ndarray, np.ndarray]:
        """(column, row) float pixel coordinates of sensor-frame points in ``panel``.

        >>> lay = BevLayout(GridSpec(), panels=1, px_per_m=10.0)
        >>> [float(v) for v in lay.pixel(0, 70.0, 30.0)]  # the far-left corner of the grid
        [80.0, 56.0]
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        col = (
            self.left
            + panel * (self.panel_width + self.gap)
            + (self.grid.y_max - y) * self.px_per_m
        )
        row = self.top + (self.grid.x_max - x) * self.px_per_m
        return np.asarray(col), np.asarray(row)

    def add_panel_axes(self, fig, panel: int):
        """The matplotlib axes of ``panel`` on ``fig`` (a figure of ``width`` x ``height``
        pixels), placed in figure fractions at the panel's pixel rectangle."""
        W, H = self.width, self.height
        left = self.left + panel * (self.panel_width + self.gap)
        return fig.add_axes(
            [left / W, self.bottom / H, self.panel_width / W, self.panel_height / H]
        )


def finish_bev_panel(ax, grid: GridSpec, name: str, vmap: VectorMap) -> None:
    """Sets a BEV panel's view and labels: limits to ``grid`` with sensor x up and y left
    (the ``BevLayout`` orientation), axis labels saying so, and the title ``name`` with the
    element count of each class of ``vmap``."""
    ax.set_xlim(grid.y_max, grid.y_min)
    ax.set_ylim(grid.x_min, grid.x_max)
    ax.set_xlabel("y [m]  (sensor left <-)", fontsize=8)
    ax.set_ylabel("x [m]  (sensor forward, up; not north)", fontsize=8)
    ax.tick_params(labelsize=7)
    counts = ", ".join(f"{len(vmap.of_class(c))} {CLASS_NAMES[c]}" for c in MAP_CLASSES)
    ax.set_title(f"{name}: {counts}", fontsize=8)


def bev_layout(grid: GridSpec, *, panels: int = 1, px_per_m: float | None = None) -> BevLayout:
    """The layout ``render_bev`` uses (default scale: one pixel per grid cell)."""
    if panels not in (1, 2):
        raise ValueError(f"panels must be 1 or 2, got {panels}")
    scale = 1.0 / grid.cell if px_per_m is None else float(px_per_m)
    if not scale > 0:
        raise ValueError(f"px_per_m must be > 0, got {px_per_m}")
    return BevLayout(grid=grid, panels=panels, px_per_m=scale)


def _rgb(cls: int) -> tuple[float, float, float]:
    r, g, b = CLASS_COLORS_RGB[cls]
    return (r / 255.0, g / 255.0, b / 255.0)


def _draw_map(ax, vmap: VectorMap, line_px: float, dpi: int) -> None:
    lw = line_px * 72.0 / dpi
    for e in vmap.elements:
        xy = e.xy
        color = _rgb(int(e.cls))
        if e.is_polygon:
            ring = np.vstack([xy, xy[:1]])
            ax.fill(ring[:, 1], ring[:, 0], color=color, alpha=0.25, linewidth=0, zorder=2)
            ax.plot(
                ring[:, 1], ring[:, 0], color=color, linewidth=lw, solid_joinstyle="miter", zorder=3
            )
        else:
            ax.plot(xy[:, 1], xy[:, 0], color=color, linewidth=lw, solid_capstyle="butt", zorder=4)


def render_bev(
    path: str | Path,
    bev_intensity: ArrayIn,
    grid: GridSpec,
    pred: VectorMap,
    gt: VectorMap | None = None,
    *,
    px_per_m: float | None = None,
    line_px: float = 3.0,
    title: str | None = None,
) -> Path:
    """Writes a PNG of the BEV intensity image with the predicted map (and the GT beside it).

    Args:
      path: output PNG.
      bev_intensity: (nx, ny) mean intensity in [0, 1] indexed ``[i, j]`` = ``[x, y]`` cell
        (``GridSpec``'s order), or (nx, ny, C) whose channel 0 is used (``bev.bev_image``).
      grid: the grid of ``bev_intensity``.
      pred: the map to draw (sensor frame).
      gt: ground truth, drawn in a second panel on the same image when given.
      px_per_m: picture scale; default one pixel per grid cell.
      line_px: line width in pixels.
      title: a line above the panels.

    Returns:
      The path written. ``bev_layout(grid, panels=1 or 2, px_per_m=...)`` gives its pixel
      geometry.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    img = np.asarray(bev_intensity, dtype=np.float64)
    if img.ndim == 3:
        img = img[..., 0]
    if img.shape != grid.shape:
        raise ValueError(f"bev_intensity: expected shape {grid.shape} (nx, ny), got {img.shape}")
    for name, m in (("pred", pred), ("gt", gt)):
        if m is not None and m.frame != FRAME_LIDAR:
            raise ValueError(f"render_bev: {name} is in {m.frame!r}; expected {FRAME_LIDAR!r}")
    lay = bev_layout(grid, panels=1 if gt is None else 2, px_per_m=px_per_m)
    W, H = lay.width, lay.height
    fig = Figure(figsize=(W / lay.dpi, H / lay.dpi), dpi=lay.dpi)
    FigureCanvasAgg(fig)
    fig.patch.set_facecolor("white")
    # Displayed rows run from x_max (top) to x_min, columns from y_max (left) to y_min.
    shown = np.clip(np.nan_to_num(img[::-1, ::-1], nan=0.0), 0.0, 1.0)
    maps = [("prediction", pred)] + ([("ground truth", gt)] if gt is not None else [])
    for k, (name, vmap) in enumerate(maps):
        ax = lay.add_panel_axes(fig, k)
        ax.imshow(
            shown, cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest", origin="upper",
            extent=(grid.y_max, grid.y_min, grid.x_min, grid.x_max), aspect="auto", zorder=1,
        )  # fmt: skip
        _draw_map(ax, vmap, line_px, lay.dpi)
        finish_bev_panel(ax, grid, name, vmap)
    handles = [Line2D([0], [0], color=_rgb(int(c)), linewidth=3) for c in MAP_CLASSES]
    fig.legend(
        handles, [CLASS_NAMES[c] for c in MAP_CLASSES], loc="upper right", ncol=3, fontsize=7,
        frameon=False, bbox_to_anchor=(1.0 - lay.right / W, 1.0),
    )  # fmt: skip
    if title:
        fig.text(lay.left / W, 1.0 - 8 / H, title, fontsize=8, va="top", ha="left")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=lay.dpi, metadata={"Software": None})
    return atomic.write_bytes(path, buf.getvalue())


# --------------------------------------------------------------------------------------------
# Camera overlay
# --------------------------------------------------------------------------------------------


def lift_to_plane(xy: ArrayIn, plane_4: ArrayIn) -> np.ndarray:
    """(P, 3) points of the plane ``a x + b y + c z + d = 0`` above/below (P, 2) ``xy``.

    >>> lift_to_plane([[1.0, 2.0]], [0.0, 0.0, 1.0, 1.7]).tolist()
    [[1.0, 2.0, -1.7]]
    """
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    a, b, c, d = (float(v) for v in np.asarray(plane_4, dtype=np.float64).reshape(4))
    if abs(c) < 1e-6:
        raise ValueError(
            "ground_plane_4: the plane is vertical (c = 0); cannot lift points onto it"
        )
    z = -(a * p[:, 0] + b * p[:, 1] + d) / c
    return np.c_[p, z]


def _clip_segment(
    p: np.ndarray, q: np.ndarray, near: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """Clips the camera-frame segment pq to z >= near."""
    zp, zq = p[2], q[2]
    if zp < near and zq < near:
        return None
    if zp >= near and zq >= near:
        return p, q
    t = (near - zp) / (zq - zp)
    x = p + t * (q - p)
    return (x, q) if zp < near else (p, x)


def _clip_polygon(poly: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clipping of a camera-frame polygon to z >= near."""
    out = []
    n = len(poly)
    for i in range(n):
        cur, nxt = poly[i], poly[(i + 1) % n]
        cin, nin = cur[2] >= near, nxt[2] >= near
        if cin:
            out.append(cur)
        if cin != nin:
            t = (near - cur[2]) / (nxt[2] - cur[2])
            out.append(cur + t * (nxt - cur))
    return np.asarray(out).reshape(-1, 3)


def _project(K: np.ndarray, pc: np.ndarray) -> np.ndarray:
    uvw = pc @ K.T
    return uvw[:, :2] / uvw[:, 2:3]


def render_camera_overlay(
    path: str | Path,
    image_rgb: ArrayIn,
    calibration: Calibration,
    vmap: VectorMap,
    ground_plane_4: ArrayIn,
    *,
    line_px: int = 3,
    near: float = 0.5,
) -> Path:
    """Writes a PNG of the camera image with the map projected into it.

    Each element's planar vertices are lifted onto the ground plane ``a x + b y + c z + d = 0``
    (sensor frame), moved into the camera frame with ``calibration.T_cam_lidar`` (as given, the
    way labels were projected), clipped to ``z_cam >= near`` (segments and polygons are cut
    at that plane, so nothing behind the camera is drawn), and projected with ``K``. Lines are
    drawn ``line_px`` wide; crossings as outline plus a translucent fill. An image whose size
    differs from ``calibration.image_size`` uses ``calibration.scaled``.

    Args:
      path: output PNG.
      image_rgb: (H, W, 3) uint8.
      calibration: the camera's calibration.
      vmap: the map, in the sensor frame.
      ground_plane_4: ``[a, b, c, d]`` of the ground plane in the sensor frame, ``c != 0``.
      line_px: line width in pixels.
      near: near clipping distance in front of the camera, metres.

    Returns:
      The path written.
    """
    from PIL import Image, ImageDraw

    img = np.asarray(image_rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"image_rgb: expected (H, W, 3) uint8, got {img.shape} {img.dtype}")
    if vmap.frame != FRAME_LIDAR:
        raise ValueError(
            f"render_camera_overlay: the map is in {vmap.frame!r}; expected {FRAME_LIDAR!r}"
        )
    if not near > 0:
        raise ValueError(f"near must be > 0, got {near}")
    h, w = img.shape[:2]
    calib = calibration if calibration.image_size == (w, h) else calibration.scaled(w, h)
    K = calib.K
    T = calib.T_cam_lidar
    base = Image.fromarray(img, mode="RGB").convert("RGBA")
    overlay = Image.new("RGBA", (w, h), (0, 0, 0, 0))
    fill_layer = Image.new("RGBA", (w, h), (0, 0, 0, 0))
    draw = ImageDraw.Draw(overlay)
    fill_draw = ImageDraw.Draw(fill_layer)
    for e in vmap.elements:
        pts = lift_to_plane(e.xy, ground_plane_4)
        pc = pts @ T[:3, :3].T + T[:3, 3]
        color = tuple(CLASS_COLORS_RGB[int(e.cls)]) + (255,)
        if e.is_polygon:
            clipped = _clip_polygon(pc, near)
            if len(clipped) >= 3:
                uv = _project(K, clipped)
                fill_draw.polygon([tuple(map(float, q)) for q in uv], fill=color[:3] + (70,))
            segs = [(pc[i], pc[(i + 1) % len(pc)]) for i in range(len(pc))]
        else:
            segs = [(pc[i], pc[i + 1]) for i in range(len(pc) - 1)]
        for p, q in segs:
            c = _clip_segment(p, q, near)
            if c is None:
                continue
            uv = _project(K, np.stack(c))
            draw.line(
                [tuple(map(float, uv[0])), tuple(map(float, uv[1]))], fill=color, width=int(line_px)
            )
    out = Image.alpha_composite(Image.alpha_composite(base, fill_layer), overlay).convert("RGB")
    buf = io.BytesIO()
    out.save(buf, format="PNG", optimize=False)
    return atomic.write_bytes(path, buf.getvalue())
