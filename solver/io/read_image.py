"""Image files for the command line: read a texture, encode a baked one as PNG.

Through Pillow, which matplotlib (a command-line dependency) depends on and which is
imported only here, when a file is read or written: the Blender add-on uses Blender's own
images and never imports this module. Arrays follow :mod:`solver.bake`: ``(h,w,c)`` with
row 0 at the *bottom* of the picture (``v = 0``), while files store the top row first.
"""

import io
from pathlib import Path

import numpy as np

from ..errors import LCDError


def _pil():
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        raise LCDError("reading and writing images needs Pillow (pip install pillow)") from None
    return Image


def read_image(path):
    """Read a PNG, JPEG (or any format Pillow reads) as an array, row 0 at the bottom.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    image : (h,w,c) uint8, uint16 or float32
        ``c`` is 1 (grey), 2 (grey and alpha), 3 (RGB) or 4 (RGBA); values as stored in
        the file (no colour-space conversion).

    Raises
    ------
    LCDError
        Missing or unreadable file (named).
    """
    path = Path(path)
    if not path.is_file():
        raise LCDError(f"{path}: no such image file")
    Image = _pil()
    try:
        with Image.open(path) as im:
            im.load()
            if im.mode == "P":
                im = im.convert("RGBA" if "transparency" in im.info else "RGB")
            elif im.mode in ("1", "CMYK", "YCbCr", "LAB", "HSV"):
                im = im.convert("RGB")
            elif im.mode.startswith("I;16"):
                arr = np.asarray(im, dtype=np.uint16)
                return np.ascontiguousarray(arr[::-1, :, None])
            elif im.mode == "I":
                im = im.convert("F")
            arr = np.asarray(im)
    except (OSError, ValueError) as e:
        raise LCDError(f"{path}: cannot read image ({e})") from None
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.dtype == np.float64:
        arr = arr.astype(np.float32)
    return np.ascontiguousarray(arr[::-1])


def png_bytes(image):
    """Encode an image (row 0 at the bottom, values in [0, 1]) as an 8-bit RGBA PNG.

    Parameters
    ----------
    image : (h,w,4) float

    Returns
    -------
    bytes
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 3 or img.shape[2] != 4:
        raise LCDError(f"image to write must be (h,w,4), got shape {img.shape}")
    data = np.round(np.clip(img[::-1], 0.0, 1.0) * 255.0).astype(np.uint8)
    buf = io.BytesIO()
    _pil().fromarray(np.ascontiguousarray(data), "RGBA").save(buf, format="PNG")
    return buf.getvalue()
