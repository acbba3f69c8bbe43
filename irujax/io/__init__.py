"""Reading and writing the on-disk data of V2X-Seq-SPD / DAIR-V2X infrastructure sides.

Every reader is tolerant where the real data varies and
raises a one-line ``IrujaxError`` (file + field) where it cannot go on.
"""

from irujax.io.calib import (
    Extrinsic,
    Intrinsics,
    calibration_checks,
    read_calibration,
    read_extrinsic,
    read_intrinsics,
)
from irujax.io.dataset import (
    LAYOUT_DAIR_C,
    LAYOUT_DAIR_I,
    LAYOUT_SPD,
    DatasetIndex,
    find_side,
    index_dataset,
    load_frame,
    open_dataset,
)
from irujax.io.images import encode_jpeg, image_size, read_image
from irujax.io.pairing import pair_by_timestamp
from irujax.io.pcd import PointCloud, encode_pcd, read_pcd, write_pcd
from irujax.io.spd_writer import SpdWriter
from irujax.io.v2x_map import parse_point, read_v2x_map, write_v2x_map

__all__ = [
    "LAYOUT_DAIR_C",
    "LAYOUT_DAIR_I",
    "LAYOUT_SPD",
    "DatasetIndex",
    "find_side",
    "index_dataset",
    "load_frame",
    "open_dataset",
    "pair_by_timestamp",
    "Extrinsic",
    "Intrinsics",
    "PointCloud",
    "SpdWriter",
    "calibration_checks",
    "encode_jpeg",
    "encode_pcd",
    "image_size",
    "parse_point",
    "read_calibration",
    "read_extrinsic",
    "read_image",
    "read_intrinsics",
    "read_pcd",
    "read_v2x_map",
    "write_pcd",
    "write_v2x_map",
]
