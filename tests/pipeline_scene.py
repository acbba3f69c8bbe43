"""A tiny analytic roadside scene and fixed-weight 'networks' for pipeline tests.

The scene: a flat road at z = -1.7 m in the sensor frame with two solid lane dividers
(0.15 m wide, at y = +-1.75 m) and a stop line (0.4 m wide, at x = 30 m, |y| < 3.5 m), a box
standing on the road (off-ground points), a camera 0.5 m above the LiDAR pitched 15 degrees
down. The image is rendered exactly by back-projecting every pixel onto the road.

The networks are NNX modules with fixed weights: the camera one calls a pixel paint when its
red channel is bright, the BEV one calls a cell paint when its mean intensity is high, and
both tell dividers from the stop line by the local orientation they are told in advance
(``stop_line_x``), which keeps the test about the pipeline's plumbing, not about learning.
"""

import numpy as np
from flax import nnx

from irujax import geometry
from irujax.models import CAMERA_MEAN, CAMERA_STD
from irujax.segment import SegNet, split_network
from irujax.types import Calibration, GridSpec

GROUND_Z = -1.7
DIVIDERS_Y = (-1.75, 1.75)
DIVIDER_HALF_WIDTH = 0.075
STOP_LINE_X = 30.0
STOP_LINE_HALF_WIDTH = 0.2
STOP_LINE_HALF_LENGTH = 3.5
X_RANGE = (12.0, 45.0)
GRID = GridSpec(x_min=10.0, y_min=-8.0, cell=0.1, nx=400, ny=160)


def paint_class(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Ground-truth class of road points (0 road, 1 divider, 2 stop line)."""
    inside = (x >= X_RANGE[0]) & (x <= X_RANGE[1])
    cls = np.zeros(np.shape(x), np.int32)
    for yd in DIVIDERS_Y:
        cls[inside & (np.abs(y - yd) < DIVIDER_HALF_WIDTH)] = 1
    stop = (np.abs(x - STOP_LINE_X) < STOP_LINE_HALF_WIDTH) & (np.abs(y) < STOP_LINE_HALF_LENGTH)
    cls[stop] = 2
    return cls


def calibration(width: int = 640, height: int = 360, pitch_deg: float = 15.0) -> Calibration:
    p = np.deg2rad(pitch_deg)
    R = np.array(
        [
            [0.0, -1.0, 0.0],  # camera x = right = -y
            [-np.sin(p), 0.0, -np.cos(p)],  # camera y = down
            [np.cos(p), 0.0, -np.sin(p)],  # camera z = forward, pitched down
        ]
    )
    c = np.array([0.0, 0.0, 0.5])
    T = geometry.make_transform(R, -R @ c)
    f = 0.8 * width
    K = np.array([[f, 0, width / 2], [0, 1.07 * f, height / 2], [0, 0, 1.0]])
    return Calibration(K=K, image_size=(width, height), T_cam_lidar=T)


def render_image(cal: Calibration) -> np.ndarray:
    """The camera image: grey road, white paint, dark sky; exact back-projection per pixel."""
    w, h = cal.image_size
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays_cam = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(cal.K).T
    R = cal.T_cam_lidar_rigid[:3, :3]
    c = cal.camera_center_lidar
    rays = rays_cam @ R  # R^T applied to row vectors
    t = (GROUND_Z - c[2]) / np.where(rays[..., 2] < -1e-9, rays[..., 2], np.nan)
    x = c[0] + t * rays[..., 0]
    y = c[1] + t * rays[..., 1]
    img = np.full((h, w, 3), 20, np.uint8)
    road = np.isfinite(t) & (t > 0)
    img[road] = 90
    cls = np.where(road, paint_class(np.nan_to_num(x), np.nan_to_num(y)), 0)
    img[cls > 0] = 235
    return img


def lidar_points(rng: np.random.Generator, spacing: float = 0.07) -> tuple[np.ndarray, np.ndarray]:
    """Road points with paint intensities plus a box of off-ground points."""
    xs = np.arange(X_RANGE[0], X_RANGE[1], spacing)
    ys = np.arange(-6.0, 6.0, spacing)
    x, y = (a.ravel() for a in np.meshgrid(xs, ys, indexing="ij"))
    x = x + rng.uniform(-0.3, 0.3, x.shape) * spacing
    y = y + rng.uniform(-0.3, 0.3, y.shape) * spacing
    z = GROUND_Z + rng.normal(0, 0.01, x.shape)
    inten = np.where(paint_class(x, y) > 0, 0.8, 0.1) + rng.normal(0, 0.02, x.shape)
    box = rng.uniform([20.0, 3.0, GROUND_Z + 0.2], [24.0, 5.0, GROUND_Z + 1.5], (3000, 3))
    pts = np.concatenate([np.c_[x, y, z], box]).astype(np.float32)
    inten = np.concatenate([inten, np.full(len(box), 0.3)]).clip(0, 1).astype(np.float32)
    return pts, inten


def stop_line_rows(cal: Calibration) -> tuple[float, float]:
    """Image rows (v) between which the stop line's paint band projects."""
    v = []
    for x in (STOP_LINE_X - 0.3, STOP_LINE_X + 0.3):
        q = cal.projection @ np.array([x, 0.0, GROUND_Z, 1.0])
        v.append(q[1] / q[2])
    return min(v), max(v)


class FixedCameraNet(nnx.Module):
    """Paint = bright red channel; class 2 inside the stop line's row band, else class 1.

    ``rows`` are image rows of an image ``height`` rows high (default: ``rows`` are of the
    input itself); an input of another height sees the band at the same place in the view
    (multi-scale inference runs the net at several sizes)."""

    def __init__(self, rows: tuple[float, float], threshold_rgb: float = 180.0,
                 height: int | None = None):  # fmt: skip
        thr = (threshold_rgb / 255.0 - CAMERA_MEAN[0]) / CAMERA_STD[0]
        self.threshold = nnx.Param(np.float32(thr))
        self.rows = nnx.Param(np.asarray(rows, np.float32))
        self.height = height

    def __call__(self, x):
        import jax.numpy as jnp

        paint = 30.0 * (x[..., 0] - self.threshold[...])
        k = 1.0 if self.height is None else self.height / x.shape[1]
        v = (jnp.arange(x.shape[1], dtype=jnp.float32)[None, :, None] + 0.5) * k
        band = (v >= self.rows[...][0]) & (v <= self.rows[...][1])
        z = jnp.zeros_like(paint)
        return jnp.stack([z, jnp.where(band, -10.0, paint), jnp.where(band, paint, -10.0),
                          z - 10.0], axis=-1)  # fmt: skip


class FixedBevNet(nnx.Module):
    """Paint = high mean intensity; class 2 inside the stop line's x band, else class 1."""

    def __init__(self, grid: GridSpec):
        xs = grid.x_min + (np.arange(grid.nx) + 0.5) * grid.cell
        band = (np.abs(xs - STOP_LINE_X) < 0.5).astype(np.float32)
        self.stop_band = nnx.Param(band)

    def __call__(self, x):
        import jax.numpy as jnp

        nx = self.stop_band[...].shape[0]
        band = jnp.pad(self.stop_band[...], (0, x.shape[1] - nx))[None, :, None]
        paint = 30.0 * (x[..., 0] - 0.45) * x[..., 1]
        z = jnp.zeros_like(paint)
        return jnp.stack([z, jnp.where(band > 0, -10.0, paint), jnp.where(band > 0, paint, -10.0),
                          z - 10.0], axis=-1)  # fmt: skip


def networks(cal: Calibration, grid: GridSpec = GRID) -> tuple[SegNet, SegNet]:
    cam = split_network(FixedCameraNet(stop_line_rows(cal), height=cal.image_size[1]),
                        {"input_size": list(cal.image_size)})  # fmt: skip
    bev_net = split_network(FixedBevNet(grid), {})
    return cam, bev_net
