"""Read and write images. Files given by users are untrusted: every failure is a one-line
`SkyrouteError` naming the file and the problem, never a traceback or a hang.

Images become `uint8 (H,W,3)` RGB arrays, the convention all of skyroute works on.
"""

from __future__ import annotations

import contextlib
import io
import os
import warnings
from collections.abc import Iterator

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from skyroute.errors import SkyrouteError
from skyroute.io.atomic import atomic_path
from skyroute.io.files import read_input
from skyroute.limits import MAX_SIDE, MIN_SIDE

#: The most pixels an input image may have (4096²): larger images would need gigabytes for
#: the per-class probability maps; crop or downsample them first.
MAX_PIXELS = MAX_SIDE * MAX_SIDE
#: File suffixes listed as images when a folder of them is read (compared in lower case).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")


def read_image(path: str | os.PathLike, *, max_pixels: int = MAX_PIXELS) -> np.ndarray:
    """Read an image file as `uint8 (H,W,3)` RGB.

    Checks the header (format, size) before decoding any pixel data, so a tiny file that
    claims a huge size (a decompression bomb) is refused cheaply. Grey, palette, 16-bit and
    alpha images are converted to RGB (alpha is dropped). An EXIF orientation is applied,
    so rows and columns are those an image viewer shows. The file is read to at most
    `io.files.MAX_INPUT_BYTES` (a pipe or /dev/stdin works; /dev/zero is refused).
    """
    data = read_input(path, "image file")
    return decode_image(data, name=str(path), max_pixels=max_pixels)


@contextlib.contextmanager
def open_checked(source: str | os.PathLike | bytes, *, name: str, what: str = "image",
                 max_pixels: int = MAX_PIXELS, min_side: int = 1) -> Iterator[Image.Image]:
    """An untrusted image file (a path or its bytes) opened with Pillow, its size checked
    from the header before any pixel is decoded (at most `max_pixels`, at least `min_side`
    along each side): a tiny file that claims a huge size (a decompression bomb) is refused
    cheaply. Pillow's own warning for such files is one `SkyrouteError` line here, never a
    warning on stderr. Decoding errors inside the block become `SkyrouteError` too.
    """
    bomb = (Image.DecompressionBombError, Image.DecompressionBombWarning)
    with warnings.catch_warnings():
        warnings.simplefilter("error", Image.DecompressionBombWarning)
        try:
            img = Image.open(io.BytesIO(source) if isinstance(source, bytes) else source)
        except FileNotFoundError:
            raise SkyrouteError(f"{what} file not found: {name}") from None
        except UnidentifiedImageError:
            raise SkyrouteError(f"cannot read {what} {name}: not an image file (unknown "
                                "format)") from None
        except bomb:
            raise SkyrouteError(
                f"{what} is too large: {name} has over {Image.MAX_IMAGE_PIXELS} pixels, at "
                f"most {max_pixels} are allowed; crop or downsample it") from None
        except (OSError, ValueError, SyntaxError) as e:
            raise SkyrouteError(f"cannot read {what} {name}: {e}") from None
        with img:
            width, height = img.size
            if width * height > max_pixels:
                raise SkyrouteError(
                    f"{what} is too large: {name} is {width}x{height} pixels, at most "
                    f"{max_pixels} pixels are allowed; crop or downsample it"
                )
            if min(width, height) < min_side:
                raise SkyrouteError(
                    f"{what} is too small: {name} is {width}x{height} pixels, need at least "
                    f"{min_side} along each side"
                )
            try:
                yield img
            except SkyrouteError:
                raise
            except bomb:
                raise SkyrouteError(f"{what} is too large: {name}") from None
            except (OSError, ValueError, SyntaxError, EOFError) as e:
                raise SkyrouteError(
                    f"{what} file is truncated or corrupt: {name} ({e})") from None


def decode_image(data: bytes, *, name: str = "<bytes>", max_pixels: int = MAX_PIXELS
                 ) -> np.ndarray:
    """Decode image bytes to `uint8 (H,W,3)` RGB; see `read_image`."""
    if not data:
        raise SkyrouteError(f"image file is empty: {name}")
    with open_checked(data, name=name, max_pixels=max_pixels, min_side=MIN_SIDE) as img:
        if getattr(img, "n_frames", 1) > 1:
            img.seek(0)
        img.load()
        # as an image viewer shows it: phones and cameras store the sensor's pixels and an
        # EXIF orientation (6: turned 90° clockwise), and points are picked on what is shown
        try:
            upright = ImageOps.exif_transpose(img)
        except (TypeError, KeyError, IndexError, ZeroDivisionError):
            upright = img  # a malformed EXIF block: the pixels as stored
        height, width = upright.height, upright.width
        arr = _to_rgb(upright)
    if arr.shape != (height, width, 3):
        raise SkyrouteError(f"cannot decode image {name}: got pixel array of shape {arr.shape}")
    return arr


def _to_rgb(img) -> np.ndarray:
    """RGB uint8 array of a PIL image in any mode; 16-bit and float modes are rescaled."""
    if img.mode in ("I;16", "I;16B", "I;16L", "I", "F"):
        a = np.asarray(img, dtype=np.float64)
        finite = a[np.isfinite(a)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        scaled = np.zeros_like(a) if hi <= lo else (a - lo) / (hi - lo) * 255.0
        grey = np.nan_to_num(scaled, nan=0.0).round().clip(0, 255).astype(np.uint8)
        return np.repeat(grey[:, :, None], 3, axis=2)
    if img.mode != "RGB":
        img = img.convert("RGBA").convert("RGB") if "A" in img.mode or img.mode == "P" \
            else img.convert("RGB")
    return np.array(img, dtype=np.uint8)  # a writable copy (np.asarray of PIL is read-only)


def check_image_array(image: np.ndarray, *, min_side: int = MIN_SIDE,
                      any_channels: bool = False) -> np.ndarray:
    """The one check of an in-memory image: `uint8 (H,W,3)` RGB, at least `min_side`
    pixels on each side, returned C-contiguous.

    With `any_channels`, grey `(H,W)` or `(H,W,1)` is repeated to three channels and RGBA
    drops its alpha (both common for drone frames read with other tools).

    Examples
    --------
    >>> check_image_array(np.zeros((2, 2), np.uint8), min_side=1, any_channels=True).shape
    (2, 2, 3)
    >>> check_image_array(np.zeros((20, 20, 3), np.float32))
    Traceback (most recent call last):
    ...
    skyroute.errors.SkyrouteError: image must be uint8 (0-255 RGB), got dtype float32; \
convert it, e.g. (img * 255).round().astype(np.uint8) for floats in [0, 1]
    """
    if not isinstance(image, np.ndarray):
        raise SkyrouteError(f"image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise SkyrouteError(
            f"image must be uint8 (0-255 RGB), got dtype {image.dtype}; "
            "convert it, e.g. (img * 255).round().astype(np.uint8) for floats in [0, 1]")
    if any_channels:
        if image.ndim == 2:
            image = image[:, :, None]
        if image.ndim != 3 or image.shape[2] not in (1, 3, 4):
            raise SkyrouteError(
                f"image must have shape (H,W), (H,W,1), (H,W,3) or (H,W,4), got {image.shape}")
        image = np.repeat(image, 3, axis=2) if image.shape[2] == 1 else image[:, :, :3]
    if image.ndim != 3 or image.shape[2] != 3:
        raise SkyrouteError(f"image must be an RGB array of shape (H,W,3), got {image.shape}")
    if min(image.shape[:2]) < 1:
        raise SkyrouteError(f"image is empty: shape {image.shape}")
    if min(image.shape[:2]) < min_side:
        raise SkyrouteError(f"image is too small: {image.shape[1]}x{image.shape[0]} pixels")
    return np.ascontiguousarray(image)


def encode_png(array: np.ndarray) -> bytes:
    """PNG bytes of a `uint8` grey `(H,W)` or RGB `(H,W,3)` array."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(array)).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def write_png(path: str | os.PathLike, array: np.ndarray) -> None:
    """Write a PNG atomically (readers never see a half-written file)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(encode_png(array))
