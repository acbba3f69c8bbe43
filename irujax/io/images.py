"""Camera images: reading with Pillow (format sniffed from the bytes) and deterministic JPEG.

- The format is taken from the file's magic bytes, not its name: a PNG under a ``.jpg`` name
  (as in a real roadside sample of a sibling dataset) reads fine, with a note.
- Grayscale, palette, alpha and 16-bit images are converted to 8-bit RGB, with a note.
- EXIF orientation is *not* applied: calibrations are for the sensor's pixel grid. An image
  whose EXIF Orientation tag asks for a rotation or a flip gets a note saying it is used as
  stored (never silently).
- Truncated or corrupt data (Pillow raises on it, ``LOAD_TRUNCATED_IMAGES`` stays off) is a
  one-line ``DataFormatError``; a size that disagrees with the calibration is an error naming
  the image file and the ``width``/``height`` field, raised from the header before any pixel
  is decoded.
- Hardening: only regular files of at most ``MAX_IMAGE_BYTES`` are opened (a link to a device
  is refused unread); whatever exception Pillow's decoders raise on hostile bytes
  (``struct.error``, ``IndexError``, ``EOFError``, ...) is a ``DataFormatError``; Python
  warnings Pillow emits while decoding become notes, never lines on stderr; images of more than
  ``MAX_IMAGE_PIXELS`` pixels (10x a 1920x1080 frame's worth, by their header) are refused
  before decoding with "image too large" (also those beyond Pillow's own decompression-bomb
  limit, which Pillow refuses while opening).
"""

import functools
import io
import logging
import re
import warnings
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike
from PIL import Image

from irujax.errors import DataFormatError, IrujaxError
from irujax.io._files import MiB, check_regular_file, note

log = logging.getLogger(__name__)

MAX_IMAGE_BYTES = 512 * MiB
"""Larger image files are refused unread (a 1920x1080 JPEG is about 0.5 MB)."""
MAX_IMAGE_PIXELS = 64 * 1024 * 1024
"""Images whose header announces more pixels are refused before decoding (192 MB as RGB)."""

_EXT_FORMATS = {".jpg": "JPEG", ".jpeg": "JPEG", ".png": "PNG", ".bmp": "BMP", ".tif": "TIFF",
                ".tiff": "TIFF"}


_note = functools.partial(note, log=log)
"""``note`` on this module's logger."""


def _magic_format(path: Path) -> str:
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError:
        return "image"
    if head.startswith(b"\xff\xd8\xff"):
        return "JPEG"
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "PNG"
    return "image"


def _reason(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return text[0][:120] if text else type(e).__name__


def _open(path: Path, notes: list[str] | None = None) -> Image.Image:
    check_regular_file(path, field="image_path", what="image file", max_bytes=MAX_IMAGE_BYTES)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            im = Image.open(path)
    except Image.DecompressionBombError as e:  # Pillow's own limit, checked while opening
        fmt = _magic_format(path)
        pixels = re.search(r"\((\d+) pixels\)", str(e))
        size = f"{int(pixels.group(1)):,} pixels" if pixels else "more pixels than Pillow opens"
        raise DataFormatError(f"image too large: the header announces {size}, more than the "
                              f"{MAX_IMAGE_PIXELS:,} any camera frame here has", path=path,
                              field=f"{fmt} data") from None  # fmt: skip
    except Image.UnidentifiedImageError:
        with open(path, "rb") as f:
            head = f.read(8)
        raise DataFormatError(f"not a JPEG/PNG image (first bytes {head!r})", path=path,
                              field="image data") from None
    except Exception as e:  # noqa: BLE001 - any decoder failure on hostile bytes
        fmt = _magic_format(path)
        raise DataFormatError(f"truncated or corrupt {fmt} data ({_reason(e)})", path=path,
                              field=f"{fmt} data") from None
    for c in caught:
        _note(notes, f"{path}: {im.format or 'image'} data: {_reason(c.message)}")
    width, height = im.size
    if width * height > MAX_IMAGE_PIXELS:
        im.close()
        raise DataFormatError(f"image too large: the header announces {width}x{height} "
                              f"pixels, more than the {MAX_IMAGE_PIXELS:,} any camera frame here "
                              "has", path=path, field=f"{im.format or 'image'} data")
    return im


def image_size(path: str | Path) -> tuple[int, int]:
    """(width, height) of an image from its header only (no decoding)."""
    path = Path(path)
    with _open(path) as im:
        return (int(im.size[0]), int(im.size[1]))


def read_image(
    path: str | Path,
    *,
    expected_size: tuple[int, int] | list[int] | None = None,
    size_source: str | None = None,
    notes: list[str] | None = None,
) -> np.ndarray:
    """Reads an image as (H, W, 3) uint8 RGB.

    Args:
      path: the image file (JPEG or PNG, whatever its name says).
      expected_size: (width, height) the calibration gives; a different size is an error.
      size_source: where ``expected_size`` came from (named in the error), e.g. the
        intrinsics file.
      notes: receives lines about conversions (grayscale -> RGB, PNG under a .jpg name).

    Raises:
      MissingDataError: the file does not exist.
      DataFormatError: not an image, truncated or corrupt data, size mismatch.
    """
    path = Path(path)
    with _open(path, notes) as im:
        fmt = im.format or "image"
        if expected_size is not None and tuple(im.size) != tuple(expected_size):
            src = f" ({size_source})" if size_source else ""
            raise DataFormatError(
                f"image is {im.size[0]}x{im.size[1]} but the calibration{src} says width "
                f"{expected_size[0]}, height {expected_size[1]}", path=path, field="width/height")
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                im.load()
                rgb = _to_rgb(im, path, notes)
                orientation = _exif_orientation(im)
        except IrujaxError:
            raise
        except Exception as e:  # noqa: BLE001 - any decoder failure on hostile bytes
            raise DataFormatError(f"truncated or corrupt {fmt} data ({_reason(e)})", path=path,
                                  field=f"{fmt} data") from None
        for w in caught:
            if not issubclass(w.category, Image.DecompressionBombWarning):
                _note(notes, f"{path}: {fmt} data: {_reason(w.message)}")
        if orientation not in (None, 1):
            _note(notes, f"{path}: EXIF orientation {orientation} "
                  f"({_ORIENTATIONS.get(orientation, 'unknown')}) not applied: the calibration "
                  "is for the sensor's pixel grid, so the image is used as stored")
        expected_fmt = _EXT_FORMATS.get(path.suffix.lower())
        if expected_fmt is not None and expected_fmt != fmt:
            _note(notes, f"{path}: {fmt} data under a {path.suffix} name; read as {fmt}")
    return rgb


_ORIENTATIONS = {2: "mirrored", 3: "rotated 180°", 4: "flipped vertically",
                 5: "mirrored and rotated 90° clockwise", 6: "rotated 90° clockwise",
                 7: "mirrored and rotated 90° counter-clockwise",
                 8: "rotated 90° counter-clockwise"}
_EXIF_ORIENTATION = 0x0112


def _exif_orientation(im: Image.Image) -> int | None:
    """The EXIF Orientation tag (1-8), or None when the image has none (or unreadable EXIF)."""
    try:
        value = im.getexif().get(_EXIF_ORIENTATION)
    except Exception:  # noqa: BLE001 - hostile EXIF bytes: no usable orientation
        return None
    return value if isinstance(value, int) else None


def _to_rgb(im: Image.Image, path: Path, notes: list[str] | None) -> np.ndarray:
    """The loaded image as contiguous (H, W, 3) uint8 RGB; conversions are noted."""
    fmt = im.format or "image"
    mode = im.mode
    if mode == "RGB":
        rgb = np.asarray(im, dtype=np.uint8)
    elif mode in ("I;16", "I;16B", "I;16L", "I;16N", "I"):
        a = np.asarray(im).astype(np.float64)
        top = 65535.0 if mode.startswith("I;16") else max(float(a.max()), 1.0)
        g = np.clip(np.round(a * (255.0 / top)), 0, 255).astype(np.uint8)
        rgb = np.repeat(g[..., None], 3, axis=2)
        _note(notes, f"{path}: {mode} grayscale image converted to 8-bit RGB")
    elif mode in ("1", "L", "LA", "P", "PA", "RGBA", "RGBX", "CMYK", "YCbCr", "LAB", "HSV"):
        rgb = np.asarray(im.convert("RGB"), dtype=np.uint8)
        what = "grayscale" if mode in ("1", "L", "LA") else mode
        _note(notes, f"{path}: {what} image converted to RGB")
    else:
        raise DataFormatError(f"unsupported image mode {mode!r}", path=path,
                              field=f"{fmt} data")
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise DataFormatError(f"decoded to {rgb.shape} {rgb.dtype}, not (H, W, 3) uint8",
                              path=path, field=f"{fmt} data")
    return np.ascontiguousarray(rgb)


def encode_jpeg(image: ArrayLike, *, quality: int = 90) -> bytes:
    """Encodes (H, W, 3) uint8 RGB as baseline JPEG bytes, deterministically.

    Fixed settings: the given quality, 4:2:0 chroma subsampling, no optimisation, not
    progressive, no EXIF; identical pixels give identical bytes with one Pillow/libjpeg.
    """
    a = np.asarray(image)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"image: expected (H, W, 3) uint8 RGB, got {a.shape} {a.dtype}")
    if not 1 <= int(quality) <= 95:
        raise ValueError(f"jpeg quality must be in [1, 95], got {quality}")
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(a)).save(
        buf, format="JPEG", quality=int(quality), subsampling="4:2:0", optimize=False,
        progressive=False)
    return buf.getvalue()


def jpeg_size(data: bytes) -> tuple[int, int]:
    """(width, height) of JPEG bytes, checking that they are a complete, decodable JPEG.

    Raises:
      ValueError: not JPEG data, or it does not decode.
    """
    if not data.startswith(b"\xff\xd8\xff"):
        raise ValueError("not JPEG data (no SOI marker)")
    try:
        with Image.open(io.BytesIO(data)) as im:
            if im.format != "JPEG":
                raise ValueError(f"not JPEG data ({im.format})")
            im.load()
            return (int(im.size[0]), int(im.size[1]))
    except (OSError, SyntaxError) as e:
        raise ValueError(f"JPEG data does not decode ({e})") from None
