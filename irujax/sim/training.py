"""Training data from the simulator: camera images with label images, and BEV samples.

Every sample comes from a training scene (``irujax.sim.suite.training_seed``), never from a
benchmark scene. Sample ``j`` of a call with ``seed`` uses scene ``training_seed(seed * 2**20 +
j // views_per_scene)``: calls with different seeds never share scenes (``count`` < 2**20).
Training scenes are drawn from the randomized distribution (``training_scene``:
``SceneParams(randomize=True)``, ranges in ``irujax.sim.domain.WIDE`` and
``docs/simulator.md``): rigs, junction shapes, markings, looks and LiDARs the default
(benchmark) distribution never produces.

- ``camera_samples``: rendered directly at ``supersample`` x the requested size, JPEG-coded
  at the view's drawn quality (60-95), then reduced by box averaging (images) and by the
  majority rule for labels (a pixel gets the map class
  that covers at least half of its sub-pixels, else background). Several views per scene:
  each view redraws the camera (height, pose, intrinsics), lighting and camera style and
  takes a traffic state 3 s apart, so views differ more than consecutive frames do (each
  view redraws them from the randomized distribution).
- ``bev_samples``: ``frames`` consecutive LiDAR frames of a randomized scene (its LiDAR's
  beam table, fields of view, intensity curve and scale, drop-outs and noise drawn per
  scene, ``irujax.sim.lidar.draw_wide_lidar``); the ground returns (found by the pipeline's
  own RANSAC) are gridded into ``irujax.stages.bev.cell_stats`` (mean intensity, point count, mean
  height per cell), from which the trainer computes the network's input; the label raster
  is the ground-truth paint of the three map classes, per cell
  the class covering at least half of the cell's area (the surface's box filter over the cell).

Augmentations beyond the simulator's own randomisation (exposure, colour, blur, noise, JPEG
quality of the camera style; pose jitter of each view) belong to the training code.
"""

import numpy as np

from irujax.types import GridSpec

_PER_SEED = 2**20


def training_scene(scene_seed: int, frames: int, image_size: tuple[int, int] = (64, 36)):
    """The scene of training samples: ``make_scene(scene_seed, ...)`` from the randomized
    distribution (``SceneParams(randomize=True)``)."""
    from irujax.sim.scene import SceneParams, make_scene

    return make_scene(scene_seed, frames=frames, image_size=image_size,
                      params=SceneParams(randomize=True))


def _scene_seed(seed: int, k: int) -> int:
    from irujax.sim.suite import training_seed

    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    return training_seed(seed * _PER_SEED + k)


def _check(count: int) -> None:
    if not 0 <= count < _PER_SEED:
        raise ValueError(f"count must be in [0, {_PER_SEED}), got {count}")


def jpeg_roundtrip(img: np.ndarray, quality: int) -> np.ndarray:
    """``img`` (H, W, 3) uint8 after JPEG encoding at ``quality`` and decoding (Pillow, the
    writer's settings: ``irujax.io.images.encode_jpeg``)."""
    import io

    from PIL import Image

    from irujax.io.images import encode_jpeg

    return np.asarray(Image.open(io.BytesIO(encode_jpeg(img, quality=quality))).convert("RGB"))


def _reduce_label(lab: np.ndarray, ss: int) -> np.ndarray:
    H, W = lab.shape[0] // ss, lab.shape[1] // ss
    sub = lab[: H * ss, : W * ss].reshape(H, ss, W, ss)
    best = np.zeros((H, W), np.uint8)
    best_n = np.zeros((H, W), np.int32)
    for c in (1, 2, 3):
        n = np.sum(sub == c, axis=(1, 3))
        take = n > best_n
        best = np.where(take, c, best)
        best_n = np.where(take, n, best_n)
    return np.where(2 * best_n >= ss * ss, best, 0).astype(np.uint8)


def _reduce_image(img: np.ndarray, ss: int) -> np.ndarray:
    H, W = img.shape[0] // ss, img.shape[1] // ss
    sub = img[: H * ss, : W * ss].reshape(H, ss, W, ss, 3).astype(np.float32)
    return np.clip(np.round(sub.mean(axis=(1, 3))), 0, 255).astype(np.uint8)


def camera_samples(
    seed: int,
    count: int,
    size: tuple[int, int] = (512, 288),
    *,
    supersample: int = 2,
    views_per_scene: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` training images with per-pixel labels.

    Args:
      seed: selects the training scenes (see the module docstring).
      count: number of samples.
      size: (width, height) of the returned images.
      supersample: render at this factor and reduce.
      views_per_scene: samples drawn from one scene (each with its own camera, light, style).

    Returns:
      ``(images (count, h, w, 3) uint8 RGB, labels (count, h, w) uint8 MapClass ids)``.
    """
    from irujax.sim.render import Renderer
    from irujax.sim.scene import with_new_view

    _check(count)
    w, h = int(size[0]), int(size[1])
    if w < 8 or h < 8 or supersample < 1 or views_per_scene < 1:
        raise ValueError("size must be >= 8x8, supersample and views_per_scene >= 1")
    ss = int(supersample)
    images = np.zeros((count, h, w, 3), np.uint8)
    labels = np.zeros((count, h, w), np.uint8)
    step = 30  # 3 s between the traffic states of views
    scene = None
    for j in range(count):
        k, v = divmod(j, views_per_scene)
        if v == 0:
            scene = training_scene(_scene_seed(seed, k), step * views_per_scene, (w * ss, h * ss))
        view = with_new_view(scene, np.random.default_rng(np.random.SeedSequence([scene.seed, 5, v])))
        img, lab, _, _ = Renderer(view).camera_frame(v * step)
        img = jpeg_roundtrip(img, view.style.jpeg_quality)  # as the camera writes it
        images[j] = _reduce_image(img, ss)
        labels[j] = _reduce_label(lab, ss)
    return images, labels


def bev_label_raster(scene, grid: GridSpec) -> np.ndarray:
    """(nx, ny) uint8: per cell the map class painted over at least half of its area."""
    import jax.numpy as jnp

    from irujax.sim import surface

    xs, ys = grid.cell_centers()
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    xy = jnp.asarray(np.c_[X.ravel(), Y.ravel()], jnp.float32)
    jac = jnp.tile(jnp.asarray([[grid.cell, 0.0, 0.0, grid.cell]], jnp.float32), (xy.shape[0], 1))
    out = _evaluate(xy, jac, scene.tables)
    return np.asarray(out.label).reshape(grid.shape).astype(np.uint8)


def _evaluate(xy, jac, tables):
    import jax

    from irujax.sim import surface

    global _EVAL
    if "_EVAL" not in globals():
        _EVAL = jax.jit(surface.evaluate)
    return _EVAL(xy, jac, tables)


def lidar_cell_stats(renderer, frames: "range | list[int]", grid: GridSpec) -> np.ndarray:
    """``irujax.stages.bev.cell_stats`` of the ground returns of ``frames`` of a scene, the ground
    found as the mapping pipeline finds it (``irujax.stages.ground`` RANSAC with its default
    parameters, per frame), so a network is trained on the input it will map with.

    Returns:
      (nx, ny, 3) float32: mean intensity, point count, mean height (see ``cell_stats``).
    """
    import jax
    import jax.numpy as jnp

    from irujax.stages import bev, ground

    global _GROUND
    if "_GROUND" not in globals():
        _GROUND = jax.jit(ground.fit_ground_plane_batch, static_argnames=("params",))
    state = bev.init(grid, 1)
    bucket = 16384
    for f in frames:
        pts, inten, _, _, _, _ = renderer.lidar_frame(f)
        n = len(pts)
        cap = max(bucket, -(-n // bucket) * bucket)
        p = np.zeros((1, cap, 3), np.float32)
        i = np.zeros((1, cap), np.float32)
        v = np.zeros((1, cap), bool)
        p[0, :n], i[0, :n], v[0, :n] = pts, inten, True
        _, is_ground = _GROUND(jnp.asarray(p), jnp.asarray(v), params=ground.GroundParams())
        state = bev.update(state, p, i, is_ground, np.full((1, cap), -1, np.int32), grid=grid,
                           backend="jnp")
    return np.asarray(bev.cell_stats(state.sum_intensity, state.count, state.sum_z))


def bev_samples(
    seed: int,
    count: int,
    grid: GridSpec = GridSpec(),
    frames: int = 10,
    *,
    views_per_scene: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` BEV samples: the accumulated ground returns of ``frames`` frames.

    Args:
      seed: selects the training scenes (see the module docstring).
      count: number of samples.
      grid: the BEV grid (sensor frame).
      frames: LiDAR frames accumulated per sample (10 Hz, consecutive).
      views_per_scene: samples per scene (consecutive windows of ``frames`` frames).

    Returns:
      ``(stats (count, nx, ny, 3) float32, labels (count, nx, ny) uint8)``: per cell the
      mean intensity, point count and mean height of the ground returns
      (``lidar_cell_stats``; every BEV network input is computed from these by
      ``irujax.stages.bev.network_input``) and the label raster.
    """
    from irujax.sim.render import Renderer

    _check(count)
    if frames < 1 or views_per_scene < 1:
        raise ValueError("frames and views_per_scene must be >= 1")
    out = np.zeros((count, grid.nx, grid.ny, 3), np.float32)
    labels = np.zeros((count, grid.nx, grid.ny), np.uint8)
    renderer = label = None
    for j in range(count):
        k, v = divmod(j, views_per_scene)
        if v == 0:
            scene = training_scene(_scene_seed(seed, k), frames * views_per_scene)
            renderer = Renderer(scene)
            label = bev_label_raster(scene, grid)
        out[j] = lidar_cell_stats(renderer, range(v * frames, (v + 1) * frames), grid)
        labels[j] = label
    return out, labels
