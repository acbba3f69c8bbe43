"""The mapping pipeline: roadside frames -> vector map.

One chunk of B frames (points padded to a bucketed capacity + masks, images at one size)
goes through one jitted program, ``chunk_update``::

    class_map = camera_net(images)                      # Flax segnet, per pixel, unsure -> -1
    plane, ground = ransac(points)                      # per frame, jitted RANSAC
    cam_cls = lookup(class_map, project(ground))        # data-level fusion
    state = bev.update(state, ground, intensity, cam_cls)   # running sums + votes on the grid

so memory stays bounded however many frames are mapped. Frames with an image and no point
cloud (unpaired images, unreadable clouds) follow in chunks of their own through
``ipm_update``: their class maps are projected onto the ground plane of the LiDAR frames
(inverse perspective mapping) and add camera votes only. After the last chunk, ``finish``
segments the BEV intensity image with the BEV net (the LiDAR branch), turns the camera votes
into a class per cell (the camera branch), takes their union per class (result-level fusion)
and compacts the labelled cells (their point centroids) into padded per-class point sets;
``denoise_and_cluster`` runs statistical outlier removal and Euclidean clustering on them in
one more program; the host then fits lines and polygons (``irujax.vectorize``).

Modalities (the paper's tables): ``camera`` (camera branch only), ``lidar`` (BEV branch
only), ``fusion`` (both). ``fusion_method="vectors"`` vectorizes each branch on its own and
merges the two vector maps instead (the paper's second result-level fusion).

The networks and their preprocessing are ``irujax.segment``'s, the stages
``irujax.stages``' and ``irujax.vectorize``'s, both fusions ``irujax.fusion``'s; this module
composes them into the jitted programs (the ``*_stage`` functions take the whole config and
hand each stage its parameters) and drives those over a sequence.
"""

import dataclasses
import logging
from collections.abc import Callable, Iterable, Iterator
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from irujax import agreement, fusion, programs, segment
from irujax.stages import bev, cluster, ground, outliers, paint, project, ring_contrast
from irujax.vectorize import structure
from irujax import vectorize
from irujax.stages.cluster import ClusterParams
from irujax.stages.ground import GroundParams
from irujax.stages.outliers import OutlierParams
from irujax.stages.paint import PaintParams
from irujax.stages.project import ProjectParams
from irujax.vectorize.structure import StructureParams
from irujax.vectorize import VectorizeParams
from irujax.config import to_dict
from irujax.errors import ConfigError
from irujax.timing import StageTimer
from irujax.types import (
    CLASS_NAMES,
    FRAME_LIDAR,
    MAP_CLASSES,
    NUM_CLASSES,
    GridSpec,
    VectorMap,
    resample_matrix,
)

log = logging.getLogger(__name__)

MODALITIES = ("camera", "lidar", "fusion")
FUSION_METHODS = ("points", "vectors")


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
    """Everything that decides a map, written as JSON next to every result.

    Attributes:
      modality: ``camera``, ``lidar`` or ``fusion``.
      fusion_method: ``points`` (union of labelled points before clustering; default) or
        ``vectors`` (union of the two branches' vector maps, duplicates merged).
      max_frames: map at most this many frames (the first ones); None = all.
      chunk_size: frames per jitted chunk (B). Larger is faster on a GPU, uses more memory.
        A shorter last chunk runs with ``reader.frame_slots`` frames (the next power of two).
      point_bucket: point capacities are rounded up to a multiple of this. Every padded
        point is scored by RANSAC and scattered like a real one, so a coarse bucket costs
        time (84k-point clouds padded to 98304 at 16384: 15 % of the dense work); a fine one
        costs a compile per distinct capacity (cached across runs).
      min_labelled_capacity: smallest per-class capacity of the labelled-point program.
      grid: the BEV grid (cells, bounds).
      ground, project, camera, lidar, outliers, cluster, vectorize: stage parameters.
      paint: paint completion of the LiDAR branch's labels (``irujax.stages.paint``).
      structure: the road-structure checks of vectorization (``irujax.vectorize.structure``).
      ipm_ground_z: height of the ground plane in the sensor frame, metres, assumed when a
        sequence has no point clouds and the camera maps alone by inverse perspective mapping
        (DAIR-V2X's virtual-LiDAR ground is about 1.7 m below the origin).
      accumulate_backend: ``warp``, ``jnp`` or ``auto`` for the BEV accumulation; ``auto``
        is ``jnp`` on CPU (XLA uses every core, Warp's CPU launches one) and ``warp`` on GPUs.
    """

    modality: str = "fusion"
    fusion_method: str = "points"
    max_frames: int | None = None
    chunk_size: int = 10
    point_bucket: int = 4096
    min_labelled_capacity: int = 4096
    grid: GridSpec = GridSpec()
    ground: GroundParams = GroundParams()
    project: ProjectParams = ProjectParams()
    camera: segment.CameraParams = segment.CameraParams()
    lidar: segment.LidarParams = segment.LidarParams()
    paint: PaintParams = PaintParams()
    outliers: OutlierParams = OutlierParams()
    cluster: ClusterParams = ClusterParams()
    vectorize: VectorizeParams = VectorizeParams()
    structure: StructureParams = StructureParams()
    ipm_ground_z: float = -1.7
    accumulate_backend: str = "auto"

    def __post_init__(self):
        if self.modality not in MODALITIES:
            raise ValueError(f"modality must be one of {MODALITIES}, got {self.modality!r}")
        if self.fusion_method not in FUSION_METHODS:
            raise ValueError(
                f"fusion_method must be one of {FUSION_METHODS}, got {self.fusion_method!r}"
            )
        if self.max_frames is not None and self.max_frames < 1:
            raise ValueError(f"max_frames must be >= 1 or None, got {self.max_frames}")
        if self.chunk_size < 1 or self.point_bucket < 1 or self.min_labelled_capacity < 1:
            raise ValueError("chunk_size, point_bucket and min_labelled_capacity must be >= 1")
        if self.accumulate_backend not in (*bev.BACKENDS, "auto"):
            raise ValueError(f"accumulate_backend must be one of {(*bev.BACKENDS, 'auto')}")

    @property
    def uses_camera(self) -> bool:
        return self.modality in ("camera", "fusion")

    @property
    def camera_scales(self) -> tuple[int, ...]:
        """The camera network's inference scales: ``camera.inference_scales`` where given,
        else ``(1, 2)`` for the camera modality and ``(1,)`` beside the LiDAR branch (see
        ``segment.CameraParams``)."""
        if self.camera.inference_scales is not None:
            return self.camera.inference_scales
        return (1, 2) if self.modality == "camera" else (1,)

    @property
    def uses_lidar(self) -> bool:
        return self.modality in ("lidar", "fusion")


# --------------------------------------------------------------------------------------------
# The per-chunk program
# --------------------------------------------------------------------------------------------


class Chunk(NamedTuple):
    """A chunk of B frames, padded: what the host hands to the device.

    Attributes:
      points: (B, N, 3) float32, sensor frame, metres.
      intensity: (B, N) float32 in [0, 1].
      valid: (B, N) bool (padding points and frames without a point cloud are False).
      images: (B, H, W, 3) uint8 RGB (zeros for frames without an image).
      has_image: (B,) bool.
      P: (B, 3, 4) float32 projection into the camera class map (its size is the images').
    """

    points: Any
    intensity: Any
    valid: Any
    images: Any
    has_image: Any
    P: Any


class ChunkOutput(NamedTuple):
    """What a chunk leaves behind besides the accumulated state (diagnostics only).

    ``agreement`` is the chunk's cross-modal agreement histogram
    (``irujax.agreement.histogram``; zeros without a camera branch).
    """

    planes: Float[Array, "b 4"]
    ground_points: Int[Array, " b"]
    camera_votes: Int[Array, " b"]
    agreement: Int[Array, "2 4 d"]


def ground_stage(chunk: Chunk, *, cfg: PipelineConfig) -> tuple[Float[Array, "b 4"], Bool[Array, "b n"]]:
    """RANSAC ground plane and ground mask of every frame of the chunk."""
    return ground.fit_ground_plane_batch(chunk.points, chunk.valid, params=cfg.ground)


def camera_stage(chunk: Chunk, camera: segment.SegNet, *, cfg: PipelineConfig) -> Int[Array, "b h w"]:
    """Camera class maps of the chunk's frames (-1 = unsure), at
    ``segment.class_map_size(camera, cfg.camera_scales)``."""
    return segment.segment_camera(camera, chunk.images, min_confidence=cfg.camera.min_confidence,
                                  scales=cfg.camera_scales,
                                  fusion=cfg.camera.scale_fusion)  # fmt: skip


def camera_image_size(cfg: PipelineConfig, camera: segment.SegNet | None
                      ) -> tuple[int, int] | None:  # fmt: skip
    """(width, height) the pipeline reads a sequence's images at: the camera class map's
    (``segment.class_map_size`` at ``cfg.camera_scales``); None without a camera branch (the
    modality uses none, or no network is given)."""
    if camera is None or not cfg.uses_camera:
        return None
    return segment.class_map_size(camera, cfg.camera_scales)


def map_projection(chunk: Chunk, class_map: Int[Array, "b h w"]) -> Float[Array, "b 3 4"]:
    """The chunk's projections into ``class_map``: ``chunk.P`` where the class map has the
    chunk images' size (``irujax map`` reads images at the class map's size), else ``chunk.P``
    resampled to it (``irujax.types.resample_matrix``), e.g. for images given at another size."""
    img_hw = tuple(chunk.images.shape[1:3])
    map_hw = tuple(class_map.shape[1:3])
    P = jnp.asarray(chunk.P, jnp.float32)
    if img_hw == map_hw:
        return P
    S = resample_matrix((img_hw[1], img_hw[0]), (map_hw[1], map_hw[0]))
    return jnp.einsum("ij,bjk->bik", jnp.asarray(S, jnp.float32), P)


def lookup_stage(
    chunk: Chunk, is_ground: Bool[Array, "b n"], class_map: Int[Array, "b h w"], *,
    cfg: PipelineConfig,
) -> Int[Array, "b n"]:  # fmt: skip
    """Data-level fusion: ground points -> pixels -> class (-1 = not seen / no image)."""
    cam_cls, _ = project.camera_classes_batch(
        chunk.points, is_ground, map_projection(chunk, class_map), class_map, params=cfg.project
    )
    return jnp.where(jnp.asarray(chunk.has_image)[:, None], cam_cls, -1)


def grid_stage(
    state: bev.BevState, chunk: Chunk, is_ground: Bool[Array, "b n"], cam_cls: Int[Array, "b n"],
    *, cfg: PipelineConfig,
) -> bev.BevState:  # fmt: skip
    """Scatter-mean intensity, centroids and camera votes of the ground points per cell."""
    backend = cfg.accumulate_backend
    if backend == "auto":
        backend = "jnp" if jax.default_backend() == "cpu" else "warp"
    return bev.update(
        state, chunk.points, chunk.intensity, is_ground, cam_cls, grid=cfg.grid, backend=backend
    )


def geometry_update(
    state: bev.BevState,
    chunk: Chunk,
    class_map: Int[Array, "b h w"] | None,
    *,
    cfg: PipelineConfig,
) -> tuple[bev.BevState, ChunkOutput]:
    """The geometric part of a chunk: ground, projection + lookup into given class maps
    (None: no camera branch), gridding."""
    # ground: RANSAC plane per frame (the unit does not move, but vehicles come and go)
    planes, is_ground = ground_stage(chunk, cfg=cfg)
    if class_map is not None:
        # data-level fusion: ground points -> pixels -> class; frames without image see nothing
        cam_cls = lookup_stage(chunk, is_ground, class_map, cfg=cfg)
    else:
        cam_cls = jnp.full(is_ground.shape, -1, jnp.int32)
    # gridding: scatter-mean intensity, centroids and camera votes per BEV cell
    state = grid_stage(state, chunk, is_ground, cam_cls, cfg=cfg)
    # cross-modal agreement of the camera's classes with the LiDAR's bright ground returns
    # (nothing to compare without a camera branch: not computed)
    if class_map is not None:
        agree = agreement.chunk_histogram(chunk.points, chunk.intensity, is_ground, cam_cls)
    else:
        agree = jnp.zeros(agreement.empty_histogram().shape, jnp.int32)
    out = ChunkOutput(
        planes=planes,
        ground_points=jnp.sum(is_ground, axis=1, dtype=jnp.int32),
        camera_votes=jnp.sum(cam_cls > 0, axis=1, dtype=jnp.int32),
        agreement=agree,
    )
    return state, out


def chunk_update(
    state: bev.BevState,
    chunk: Chunk,
    camera: segment.SegNet | None,
    *,
    cfg: PipelineConfig,
) -> tuple[bev.BevState, ChunkOutput]:
    """Adds a chunk of frames to the BEV statistics (the hot path; jitted as a whole)."""
    class_map = None
    if camera is not None and cfg.uses_camera:
        # camera net: a class per pixel of the class map (multi-scale inference), -1 where unsure
        class_map = camera_stage(chunk, camera, cfg=cfg)
    return geometry_update(state, chunk, class_map, cfg=cfg)


def ipm_update(
    state: bev.BevState,
    chunk: Chunk,
    camera: segment.SegNet,
    plane: Float[Array, " 4"],
    lidar_frames: Int[Array, ""],
    *,
    cfg: PipelineConfig,
) -> tuple[bev.BevState, ChunkOutput]:
    """Image-only frames: inverse perspective mapping (IPM) of their class maps onto a plane.

    Every BEV cell centre ``(x, y)``, lifted onto ``plane`` (``a x + b y + c z + d = 0`` with
    ``c > 0``: ``z = -(a x + b y + d) / c``), is projected into each frame's class map and
    votes for the class it lands on, as a ground point there would (frames without an image,
    cells outside the image or behind the camera and unsure pixels cast no vote).

    ``lidar_frames`` (traced: one program serves both cases) is the number of frames whose
    ground points are already in ``state``:

    - ``> 0`` (fusion, or the camera modality with paired frames): only camera votes are
      added, on cells the LiDAR saw (``count > 0``), each weighted by that cell's mean ground
      points per LiDAR frame, ``w = max(1, round(count / lidar_frames))`` (rounded half up,
      in integers), so that an image-only frame weighs as much in a cell as an average paired
      frame, whose ground points vote one each. Counts, intensity and centroids, the LiDAR
      branch's input, are untouched: adding an image-only frame changes camera votes only.
    - ``== 0`` (no LiDAR ground at all): every cell a frame sees gets one vote and counts as
      one point at its centre on the plane, so the downstream branches, fusion and clustering
      run unchanged (the LiDAR intensity gate is inactive without intensities).

    Args:
      state: the accumulated grid.
      chunk: the frames; only ``images``, ``has_image`` and ``P`` are read.
      camera: the camera network.
      plane: (4,) float32 ground plane in the sensor frame (``ipm_plane``).
      lidar_frames: () int32.
      cfg: the pipeline config (grid, projection, camera confidence).

    Returns:
      ``(state, out)``; ``out.planes`` is ``plane`` per frame, ``out.camera_votes`` the number
      of cells each frame saw as a map class (unweighted).
    """
    class_map = camera_stage(chunk, camera, cfg=cfg)
    xs, ys = cfg.grid.cell_centers()
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    xy_M2 = jnp.asarray(np.stack([gx.ravel(), gy.ravel()], 1), jnp.float32)
    plane = jnp.asarray(plane, jnp.float32)
    z_M = -(xy_M2 @ plane[:2] + plane[3]) / plane[2]
    cells_M3 = jnp.concatenate([xy_M2, z_M[:, None]], axis=1)
    b = class_map.shape[0]
    pts = jnp.broadcast_to(cells_M3, (b, *cells_M3.shape))
    visible = jnp.broadcast_to(jnp.asarray(chunk.has_image)[:, None], pts.shape[:2])
    cls, _ = project.camera_classes_batch(pts, visible, map_projection(chunk, class_map),
                                          class_map, params=cfg.project)  # fmt: skip
    seen = jnp.sum(cls >= 0, axis=0, dtype=jnp.int32).reshape(cfg.grid.shape)
    votes = jnp.sum(jax.nn.one_hot(cls, NUM_CLASSES, dtype=jnp.int32), axis=0)
    n_lidar = jnp.asarray(lidar_frames, jnp.int32)
    has_lidar = n_lidar > 0
    mean_points = (2 * state.count + n_lidar) // jnp.maximum(2 * n_lidar, 1)
    weight = jnp.where(has_lidar, jnp.where(state.count > 0, jnp.maximum(mean_points, 1), 0), 1)
    votes = votes.reshape(state.votes.shape) * weight[..., None]
    # without LiDAR, a seen cell also stands for one ground point at its centre on the plane
    n = jnp.where(has_lidar, 0, seen)
    nf = n.astype(jnp.float32)
    half = jnp.float32(0.5 * cfg.grid.cell)
    state = state._replace(
        count=state.count + n,
        sum_dx=state.sum_dx + half * nf,
        sum_dy=state.sum_dy + half * nf,
        sum_z=state.sum_z + z_M.reshape(cfg.grid.shape) * nf,
        votes=state.votes + votes,
    )
    out = ChunkOutput(
        planes=jnp.broadcast_to(plane, (b, 4)),
        ground_points=jnp.zeros(b, jnp.int32),
        camera_votes=jnp.sum(cls > 0, axis=1, dtype=jnp.int32),
        agreement=jnp.zeros(agreement.empty_histogram().shape, jnp.int32),
    )
    return state, out


def ipm_plane(
    planes: np.ndarray, ground_points: np.ndarray, *, ipm_ground_z: float
) -> tuple[np.ndarray, int]:
    """The plane image-only frames are mapped onto: the LiDAR's, else ``z = ipm_ground_z``.

    The component-wise median of the RANSAC planes of the frames that found ground
    (``ground_points > 0``), renormalised to a unit normal with ``c > 0``; with no such frame,
    ``(0, 0, 1, -ipm_ground_z)``.

    Args:
      planes: (F, 4) planes ``a x + b y + c z + d = 0`` of the LiDAR frames.
      ground_points: (F,) ground points each of those frames found.
      ipm_ground_z: the configured ground height, metres.

    Returns:
      ``(plane, frames)``: (4,) float64 and how many frames' planes it is the median of.

    >>> p, n = ipm_plane(np.array([[0, 0, 1, 1.6], [0, 0, 1, 1.8], [0, 0, 1, 0]]),
    ...                  np.array([10, 12, 0]), ipm_ground_z=-1.7)
    >>> np.round(p, 6).tolist(), n
    ([0.0, 0.0, 1.0, 1.7], 2)
    """
    planes = np.asarray(planes, np.float64).reshape(-1, 4)
    ok = np.asarray(ground_points).reshape(-1) > 0
    if not ok.any():
        return np.array([0.0, 0.0, 1.0, -float(ipm_ground_z)]), 0
    p = np.median(planes[ok], axis=0)
    p = p / np.linalg.norm(p[:3])
    return (p if p[2] > 0 else -p), int(ok.sum())


# --------------------------------------------------------------------------------------------
# After the last chunk: branches, fusion, labelled points
# --------------------------------------------------------------------------------------------


def lidar_stage(
    state: bev.BevState, bev_net: segment.SegNet, *, cfg: PipelineConfig
) -> Int[Array, "nx ny"]:
    """The LiDAR branch: the BEV net's class per occupied cell (0 = none), completed along
    the paint it lies on (``irujax.stages.paint``, unless ``cfg.paint.enabled`` is off)."""
    return _lidar_branch(state, bev_net, cfg)[0]


def _lidar_branch(
    state: bev.BevState, bev_net: segment.SegNet, cfg: PipelineConfig
) -> tuple[Int[Array, "nx ny"], Float[Array, "nx ny 4"] | None]:
    """``lidar_stage``'s classes and the ring-contrast features its completion read (None
    when paint completion is off), for the camera branch's completion to reuse."""
    stats = bev.cell_stats(state.sum_intensity, state.count, state.sum_z)
    image = bev.network_input(stats, kind=bev_net.input_kind, grid=cfg.grid)
    cls = segment.segment_bev(bev_net, image, min_confidence=cfg.lidar.min_confidence)
    cls = jnp.where(state.count > 0, cls, 0)
    if not cfg.paint.enabled:
        return cls, None
    features = ring_contrast_input(stats, image, bev_net.input_kind, cfg.grid)
    return paint.complete(cls, features, grid=cfg.grid, params=cfg.paint), features


def ring_contrast_input(
    stats: Float[Array, "nx ny 3"], image: Float[Array, "nx ny c"], kind: str, grid: GridSpec
) -> Float[Array, "nx ny 4"]:
    """The ring-contrast features of the grid: the channels of the network's input ``image``
    (of input ``kind``) that hold them when the network reads them, computed otherwise."""
    parts = bev.input_parts(kind)
    if ring_contrast.INPUT_KIND not in parts:
        return bev.network_input(stats, kind=ring_contrast.INPUT_KIND, grid=grid)
    start = sum(bev.input_channels(p) for p in parts[: parts.index(ring_contrast.INPUT_KIND)])
    return image[..., start: start + ring_contrast.CHANNELS]


def fuse_stage(
    state: bev.BevState, lidar: Int[Array, "nx ny"] | None, *, cfg: PipelineConfig,
    paint_features: Float[Array, "nx ny 4"] | None = None,
) -> fusion.CellLabels:
    """The camera branch's cells from the votes, and the union with the LiDAR branch's
    (``irujax.fusion.fuse_cells`` with the modality's branches; ``paint_features``: the
    ring-contrast features of the grid when the LiDAR branch has them)."""
    return fusion.fuse_cells(state, lidar if cfg.uses_lidar else None,
                             camera=cfg.camera if cfg.uses_camera else None, grid=cfg.grid,
                             paint_params=cfg.paint, paint_features=paint_features)


def finish(
    state: bev.BevState, bev_net: segment.SegNet | None, *, cfg: PipelineConfig
) -> fusion.CellLabels:
    """The two branches on the accumulated grid and their union (result-level fusion)."""
    if bev_net is None or not cfg.uses_lidar:
        return fuse_stage(state, None, cfg=cfg)
    lidar, features = _lidar_branch(state, bev_net, cfg)
    return fuse_stage(state, lidar, cfg=cfg, paint_features=features)


class LabelledPoints(NamedTuple):
    """Per-class padded point sets after outlier removal and clustering.

    Attributes:
      points: (3, M, 3) float32 centroids of the selected cells, per map class.
      valid: (3, M) bool, points that survived outlier removal.
      support: (3, M) float32 evidence per point.
      cluster: (3, M) int32 cluster label within its class, -1 = noise / invalid.
    """

    points: Float[Array, "3 m 3"]
    valid: Bool[Array, "3 m"]
    support: Float[Array, "3 m"]
    cluster: Int[Array, "3 m"]


def select_points(
    labels: fusion.CellLabels, *, capacity: int
) -> tuple[Float[Array, "3 m 3"], Bool[Array, "3 m"], Float[Array, "3 m"]]:
    """Each map class's selected cells as a padded point set (centroids, valid, support)."""
    flat_centroid = labels.centroid.reshape(-1, 3)
    pts, val, sup = [], [], []
    for k in range(len(MAP_CLASSES)):
        (idx,) = jnp.nonzero(labels.selected[k].reshape(-1), size=capacity, fill_value=0)
        pts.append(flat_centroid[idx])
        val.append(jnp.arange(capacity) < jnp.minimum(labels.counts[k], capacity))
        sup.append(labels.support[k].reshape(-1)[idx])
    return jnp.stack(pts), jnp.stack(val), jnp.stack(sup)


def outlier_stage(
    points: Float[Array, "3 m 3"], valid: Bool[Array, "3 m"], *, cfg: PipelineConfig
) -> Bool[Array, "3 m"]:
    """Statistical outlier removal per class (k-NN mean distance > mean + std_ratio * std)."""
    return jnp.stack([
        outliers.remove_statistical_outliers(points[k], valid[k], params=cfg.outliers)
        for k in range(points.shape[0])
    ])  # fmt: skip


def cluster_stage(
    points: Float[Array, "3 m 3"], keep: Bool[Array, "3 m"], *, cfg: PipelineConfig
) -> Int[Array, "3 m"]:
    """Euclidean clustering per class at ``cfg.cluster.eps`` (the paper's 0.5 m)."""
    return jnp.stack([
        cluster.euclidean_clusters(points[k], keep[k], params=cfg.cluster)[0]
        for k in range(points.shape[0])
    ])  # fmt: skip


def denoise_and_cluster(labels: fusion.CellLabels, *, capacity: int, cfg: PipelineConfig) -> LabelledPoints:
    """SOR and Euclidean clustering of each map class's selected cells (one program)."""
    points, valid, support = select_points(labels, capacity=capacity)
    keep = outlier_stage(points, valid, cfg=cfg)
    return LabelledPoints(points, keep, support, cluster_stage(points, keep, cfg=cfg))


# module-level jitted entries (one per use case). The three that map_chunks runs once per map
# are Programs: with the compilation cache on, a new process loads them serialized instead of
# tracing and lowering them again (``irujax.programs``); ``*_jit`` are their plain jits
chunk_update_program = programs.Program("chunk_update", chunk_update, ("cfg",))
ipm_update_program = programs.Program("ipm_update", ipm_update, ("cfg",))
finish_program = programs.Program("finish", finish, ("cfg",))
chunk_update_jit = chunk_update_program.jitted
ipm_update_jit = ipm_update_program.jitted
finish_jit = finish_program.jitted
denoise_and_cluster_jit = jax.jit(denoise_and_cluster, static_argnames=("capacity", "cfg"))


def labelled_capacity(counts: np.ndarray, cfg: PipelineConfig) -> int:
    """Static capacity of the labelled-point program: the next power of two >= the largest
    per-class count (at least ``cfg.min_labelled_capacity``), so compiles stay few."""
    need = max(int(np.max(counts)) if len(counts) else 0, cfg.min_labelled_capacity)
    return 1 << (need - 1).bit_length()


# --------------------------------------------------------------------------------------------
# Vectorization on the host
# --------------------------------------------------------------------------------------------


def observation(labels: fusion.CellLabels, grid: GridSpec, *,
                paint: bool = False) -> structure.Observation:
    """What the LiDAR observed on the grid, on the host (for ``irujax.vectorize.structure``);
    with ``paint``, also the cells it sees as paint and those some class was selected on
    (stop lines beside the crossings are then searched in the paint: for maps that may use
    the LiDAR branch, not a camera-only map)."""
    occupied = labels.bev_image[..., 1] > 0
    if not paint:
        occupied, height = jax.device_get((occupied, labels.height))
        return structure.Observation(grid, np.asarray(occupied), np.asarray(height))
    occupied, height, painted, labelled = jax.device_get(
        (occupied, labels.height, labels.paint, jnp.any(labels.selected, axis=0)))  # one transfer
    return structure.Observation(grid, np.asarray(occupied), np.asarray(height),
                                 paint=np.asarray(painted), labelled=np.asarray(labelled))


def _vectorize_points(
    lp: LabelledPoints, *, cfg: PipelineConfig, source: str, frames_used: int,
    obs: structure.Observation | None = None,
) -> VectorMap:
    pts, val, sup, lab = (np.asarray(a) for a in jax.device_get(tuple(lp)))
    xy, cls, support, clusters = [], [], [], []
    offset = 0
    for k, c in enumerate(MAP_CLASSES):
        m = val[k] & (lab[k] >= 0)
        xy.append(pts[k][m, :2])
        cls.append(np.full(int(m.sum()), int(c), np.int64))
        support.append(sup[k][m])
        clusters.append(lab[k][m].astype(np.int64) + offset)
        offset += int(lab[k].max(initial=-1)) + 1
    # the points are cell centroids: their nominal spacing is the grid's cell
    params = dataclasses.replace(cfg.vectorize, point_spacing=float(cfg.grid.cell))
    return vectorize.vectorize(
        np.concatenate(xy) if xy else np.zeros((0, 2)),
        np.concatenate(cls),
        params=params,
        support_N=np.concatenate(support),
        cluster_N=np.concatenate(clusters),
        source=source,
        frames_used=frames_used,
        frame=FRAME_LIDAR,
        structure=cfg.structure,
        observation=obs,
    )


def _branch_labels(labels: fusion.CellLabels, branch: str) -> fusion.CellLabels:
    """The cell labels restricted to one branch (for vector-level fusion)."""
    classes = jnp.arange(1, NUM_CLASSES, dtype=jnp.int32)[:, None, None]
    own = (labels.camera if branch == "camera" else labels.lidar)[None] == classes
    selected = labels.selected & own
    support = jnp.where(own, labels.support, 0.0)
    counts = jnp.sum(selected, axis=(1, 2), dtype=jnp.int32)
    return labels._replace(selected=selected, support=support, counts=counts)


# --------------------------------------------------------------------------------------------
# Driving a whole sequence
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class MapResult:
    """A mapped sequence.

    Attributes:
      vector_map: the map, sensor frame.
      labels: per-cell branch results (device arrays; for pictures and diagnostics).
      state: the accumulated BEV statistics.
      frames_used: frames that went into the map.
      frames_without_image / frames_without_points: of those, how many lacked one sensor.
      planes: (F, 4) the ground plane fitted in each frame.
      seconds: wall-clock seconds per stage (blocking on device results).
      modality_note: what the pipeline actually did when a sensor was missing, or "".
      agreement: the cross-modal agreement histogram summed over the LiDAR frames
        (``irujax.agreement``; all zero without a camera branch).
    """

    vector_map: VectorMap
    labels: fusion.CellLabels
    state: bev.BevState
    frames_used: int
    frames_without_image: int
    frames_without_points: int
    planes: np.ndarray
    seconds: dict[str, float]
    modality_note: str = ""
    agreement: np.ndarray = dataclasses.field(default_factory=agreement.empty_histogram)


def initial_state(cfg: PipelineConfig) -> bev.BevState:
    """The empty grid state of a map, committed to the default device like the states that
    ``chunk_update`` returns: the first chunk then runs the same compiled program as every
    later one (an uncommitted argument makes another program, compiled once more)."""
    state = bev.init(cfg.grid, NUM_CLASSES)
    return jax.device_put(state, next(iter(state.count.devices())))


def _program_config(cfg: PipelineConfig) -> PipelineConfig:
    """``cfg`` as the jitted programs' static argument: without what only the host reads
    (``max_frames``), so that maps of 1, 10 or 50 frames share their compiled programs."""
    return dataclasses.replace(cfg, max_frames=None) if cfg.max_frames is not None else cfg


def map_chunks(
    chunks: Iterable[tuple[Chunk, int]],
    *,
    cfg: PipelineConfig,
    camera: segment.SegNet | None,
    bev_net: segment.SegNet | None,
    timer: StageTimer | None = None,
    on_chunk: Callable[[int], None] | None = None,
    counts: tuple[int, int] = (0, 0),
    meta: dict | None = None,
    ipm_chunks: Iterable[tuple[Chunk, int]] | Callable[[], Iterable[tuple[Chunk, int]]]
    | None = None,
) -> MapResult:
    """Maps a stream of prepared chunks (``(chunk, real_frames_in_it)``), then image-only ones.

    1. ``chunks``: frames with point clouds (and their images, when paired), through
       ``chunk_update``: ground, data-level fusion of the images, gridding. A frame without a
       point cloud among them adds nothing.
    2. ``ipm_chunks``: frames with an image and no point cloud (or a callable returning them,
       called once the first stream is done, so that it may hold frames whose point cloud
       turned out unreadable), through ``ipm_update`` onto ``ipm_plane`` of the LiDAR frames
       (or ``z = cfg.ipm_ground_z`` without any). They need the camera branch.

    Accumulation is a sum, so the two streams' order does not matter. When no frame of
    ``chunks`` had ground points and ``ipm_chunks`` had frames, the map is the camera's alone
    by inverse perspective mapping: the camera modality, elements ``source="ipm"`` and
    ``modality_note`` saying so.

    ``counts`` = (frames without image, frames without points) among them, for the summary.
    ``meta["ipm"]`` of the map says how many frames were mapped by IPM, onto which plane.
    """
    timer = timer or StageTimer()
    if cfg.uses_camera and camera is None and cfg.modality == "camera":
        raise ConfigError("the camera modality needs a camera network", field="--camera-model")
    if cfg.uses_lidar and bev_net is None and cfg.modality == "lidar":
        raise ConfigError("the lidar modality needs a BEV network", field="--bev-model")
    full_cfg, cfg = cfg, _program_config(cfg)
    state = initial_state(cfg)
    planes, ground_points, frames = [], [], 0
    agree = agreement.empty_histogram()
    it: Iterator = iter(chunks)
    while True:
        with timer.stage("read"):
            try:
                chunk, real = next(it)
            except StopIteration:
                break
        with timer.stage("chunk"):
            state, out = chunk_update_program(state, chunk, camera, cfg=cfg)
            timer.mark(state)
        planes.append(np.asarray(out.planes)[:real])
        ground_points.append(np.asarray(out.ground_points)[:real])
        agree += np.asarray(out.agreement, np.int64)
        frames += real
        if on_chunk is not None:
            on_chunk(real)
    ground_n = np.concatenate(ground_points) if ground_points else np.zeros(0, np.int32)
    lidar_frames = int(np.sum(ground_n > 0))
    plane, plane_frames = ipm_plane(np.concatenate(planes) if planes else np.zeros((0, 4)),
                                    ground_n, ipm_ground_z=cfg.ipm_ground_z)  # fmt: skip
    ipm_frames = 0
    if ipm_chunks is not None:
        if camera is None or not cfg.uses_camera:
            raise ConfigError("inverse perspective mapping needs the camera branch and a camera "
                              "network", field="--modality")  # fmt: skip
        it = iter(ipm_chunks() if callable(ipm_chunks) else ipm_chunks)
        plane_dev, lidar_dev = jnp.asarray(plane, jnp.float32), jnp.int32(lidar_frames)
        while True:
            with timer.stage("read"):
                try:
                    chunk, real = next(it)
                except StopIteration:
                    break
            with timer.stage("ipm"):
                state, out = ipm_update_program(state, chunk, camera, plane_dev, lidar_dev, cfg=cfg)
                timer.mark(state)
            planes.append(np.asarray(out.planes)[:real])
            ipm_frames += real
            frames += real
            if on_chunk is not None:
                on_chunk(real)
    ipm_only = ipm_frames > 0 and lidar_frames == 0
    note = ""
    if ipm_only:
        if cfg.modality != "camera":
            cfg = dataclasses.replace(cfg, modality="camera")
            full_cfg = dataclasses.replace(full_cfg, modality="camera")
        note = ("no LiDAR ground: mapped from the camera alone by inverse perspective mapping "
                f"onto the plane z = {cfg.ipm_ground_z} m (ipm_ground_z)")
    with timer.stage("branches"):
        labels = finish_program(state, bev_net, cfg=cfg)
        timer.mark(labels)
    counts_host = np.asarray(labels.counts)
    capacity = labelled_capacity(counts_host, cfg)
    # IPM alone: no LiDAR observed; the paint beside crossings only for maps with a LiDAR branch
    obs = None if ipm_only else observation(labels, cfg.grid, paint=cfg.uses_lidar)
    if cfg.fusion_method == "vectors" and cfg.modality == "fusion":
        maps = []
        for branch in ("camera", "lidar"):
            with timer.stage("denoise+cluster"):
                lp = denoise_and_cluster_jit(_branch_labels(labels, branch), capacity=capacity, cfg=cfg)
                timer.mark(lp)
            branch_obs = obs
            if branch == "camera" and obs is not None:
                branch_obs = dataclasses.replace(obs, paint=None, labelled=None)
            with timer.stage("vectorize"):
                maps.append(_vectorize_points(lp, cfg=cfg, source=branch, frames_used=frames,
                                              obs=branch_obs))
        with timer.stage("vectorize"):
            vmap = fusion.merge_maps(maps[0], maps[1])
    else:
        with timer.stage("denoise+cluster"):
            lp = denoise_and_cluster_jit(labels, capacity=capacity, cfg=cfg)
            timer.mark(lp)
        source = "ipm" if ipm_only else cfg.modality
        with timer.stage("vectorize"):
            vmap = _vectorize_points(lp, cfg=cfg, source=source, frames_used=frames, obs=obs)
    meta = dict(meta or {})
    meta.update(
        modality=cfg.modality,
        fusion_method=cfg.fusion_method,
        frames_used=frames,
        labelled_cells={CLASS_NAMES[c]: int(n) for c, n in zip(MAP_CLASSES, counts_host)},
        ipm={
            "frames": ipm_frames,
            "plane": [round(float(v), 6) for v in plane],
            "plane_from": f"median of {plane_frames} LiDAR ground planes" if plane_frames
            else "ipm_ground_z",
            "votes": "weighted by LiDAR ground points per frame" if lidar_frames
            else "one per cell, cells as ground points",
        },
        config=to_dict(full_cfg),
    )
    vmap = VectorMap(vmap.elements, frame=FRAME_LIDAR, meta={**dict(vmap.meta), **meta})
    return MapResult(
        vector_map=vmap,
        labels=labels,
        state=state,
        frames_used=frames,
        frames_without_image=counts[0],
        frames_without_points=counts[1],
        planes=np.concatenate(planes) if planes else np.zeros((0, 4), np.float32),
        seconds=dict(timer.seconds),
        modality_note=note,
        agreement=agree,
    )
