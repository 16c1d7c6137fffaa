"""Image I/O and false-colour maps for grading reports (pure numpy + Pillow, no GL).

Conventions: float images are (H, W, 3) float32 in display units 0..1 (what an 8-bit framebuffer
shows, already encoded); 8-bit images are (H, W, 3) or (H, W, 4) uint8.
"""

from __future__ import annotations

import io
import os
from functools import lru_cache
from pathlib import Path

import numpy as np
from PIL import Image, PngImagePlugin, UnidentifiedImageError

from grader.errors import InputError

PNG_LEVEL = 1
"""zlib compression level of the PNGs written (0-9)."""

NAN_COLOUR_U8 = np.array([255, 0, 255], dtype=np.uint8)
"""Magenta: how a NaN pixel is shown to the student."""

# "Hot" ramp, black -> red -> yellow -> white: luminance rises monotonically along it.
_HOT_STOPS = np.array([0.0, 1 / 3, 2 / 3, 1.0])
_HOT_RGB = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [1.0, 1.0, 1.0]])

# Magma-like ramp (samples of matplotlib's magma at 0, 1/8, ..., 1), the colour map FLIP uses.
_MAGMA_STOPS = np.linspace(0.0, 1.0, 9)
_MAGMA_RGB = np.array([
    [0.001, 0.000, 0.014],
    [0.114, 0.065, 0.277],
    [0.317, 0.072, 0.485],
    [0.513, 0.135, 0.508],
    [0.716, 0.215, 0.475],
    [0.907, 0.331, 0.391],
    [0.987, 0.536, 0.382],
    [0.996, 0.761, 0.534],
    [0.987, 0.991, 0.750],
])


def to_uint8(rgb: np.ndarray) -> np.ndarray:
    """Float (H, W, 3) display values -> uint8, as a framebuffer stores them.

    Values are clipped to [0, 1] (+Inf -> 255, -Inf -> 0) and rounded to nearest; a pixel with any
    NaN channel becomes magenta so a student can see where the NaNs are.
    """
    rgb = _require_float_rgb(rgb, "rgb")
    scaled = np.multiply(rgb, np.float32(255.0), dtype=np.float32)
    np.clip(scaled, 0.0, 255.0, out=scaled)  # keeps NaN
    np.rint(scaled, out=scaled)
    nan = np.isnan(scaled)
    has_nan = bool(nan.any())
    if has_nan:
        scaled[nan] = 0.0
    out = scaled.astype(np.uint8)
    if has_nan:
        out[nan.any(axis=2)] = NAN_COLOUR_U8
    return out


def error_heatmap(error_map: np.ndarray, max_error: float = 0.25) -> np.ndarray:
    """(H, W) error in display units -> uint8 (H, W, 3): black (no error), red, yellow, white.

    Linear in error / max_error; white means error >= max_error (display units); NaN shows as
    maximal error.
    """
    return _ramp(_normalised(error_map, max_error), _HOT_STOPS, _HOT_RGB)


def flip_heatmap(flip_map: np.ndarray) -> np.ndarray:
    """(H, W) FLIP error in 0..1 -> uint8 (H, W, 3) with a magma-like ramp (dark = no error)."""
    return _ramp(_normalised(flip_map, 1.0), _MAGMA_STOPS, _MAGMA_RGB)


def png_bytes(image_u8: np.ndarray, text: dict[str, str] | None = None) -> bytes:
    """Encode a uint8 (H, W), (H, W, 3) or (H, W, 4) image as PNG (deterministic bytes), with `text` as
    tEXt chunks (read back by png_text).

    zlib level 1: about half the time of Pillow's default level 6 on renders, for files some 30% larger.
    """
    image_u8 = np.asarray(image_u8)
    if image_u8.dtype != np.uint8:
        raise ValueError(f"png_bytes needs a uint8 image, got {image_u8.dtype}")
    if not (image_u8.ndim == 2 or (image_u8.ndim == 3 and image_u8.shape[2] in (3, 4))):
        raise ValueError(f"png_bytes needs (H, W), (H, W, 3) or (H, W, 4), got {image_u8.shape}")
    info = None
    if text:
        info = PngImagePlugin.PngInfo()
        for key, value in text.items():
            info.add_text(key, value)
    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image_u8)).save(buffer, format="PNG", compress_level=PNG_LEVEL,
                                                         pnginfo=info)
    return buffer.getvalue()


def png_text(path: str | os.PathLike[str]) -> dict[str, str]:
    """The tEXt chunks of a PNG file (those before its image data); {} when it has none or is unreadable."""
    try:
        with Image.open(path) as image:
            return {k: v for k, v in getattr(image, "text", {}).items() if isinstance(v, str)}
    except (OSError, UnidentifiedImageError, ValueError):
        return {}


def save_png(path: str | os.PathLike[str], image_u8: np.ndarray) -> None:
    """Write a uint8 image as a PNG file."""
    Path(path).write_bytes(png_bytes(image_u8))


def load_png(path: str | os.PathLike[str] | bytes, *, name: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Read a PNG (a file, or the file's bytes) -> (rgb float32 (H, W, 3) in [0, 1], coverage bool (H, W)).

    Coverage is alpha > 0 when the PNG has alpha (including palette transparency), else all True.
    16-bit greyscale is scaled by 1/65535. Unreadable or non-PNG data raise InputError(file=name or path).
    """
    if isinstance(path, bytes):
        source, path = io.BytesIO(path), name or "PNG data"
    else:
        source = path
    try:
        with Image.open(source) as image:
            if image.format != "PNG":
                raise InputError(f"not a PNG image (found {image.format or 'unknown format'})",
                                 file=str(path))
            image.load()
            return _decode(image)
    except InputError:
        raise
    except UnidentifiedImageError as exc:
        raise InputError("not a PNG image (unrecognised format)", file=str(path)) from exc
    except (OSError, ValueError, Image.DecompressionBombError) as exc:
        raise InputError(f"cannot read PNG: {exc}", file=str(path)) from exc


def _decode(image: Image.Image) -> tuple[np.ndarray, np.ndarray]:
    height, width = image.height, image.width
    if image.mode in ("I;16", "I;16B", "I;16L", "I"):
        grey = np.asarray(image, dtype=np.float32) / np.float32(65535.0)
        rgb = np.repeat(np.clip(grey, 0.0, 1.0)[:, :, None], 3, axis=2)
        return np.ascontiguousarray(rgb, dtype=np.float32), np.ones((height, width), dtype=bool)
    has_alpha = image.mode in ("RGBA", "LA", "PA", "La", "RGBa") or "transparency" in image.info
    if has_alpha:
        rgba = np.asarray(image.convert("RGBA"))
        rgb, coverage = rgba[:, :, :3], rgba[:, :, 3] > 0
    else:
        rgb, coverage = np.asarray(image.convert("RGB")), np.ones((height, width), dtype=bool)
    return rgb.astype(np.float32) / np.float32(255.0), np.ascontiguousarray(coverage)


def _require_float_rgb(rgb: np.ndarray, name: str) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"{name} must be (H, W, 3), got {rgb.shape}")
    return rgb


def _normalised(values: np.ndarray, max_value: float) -> np.ndarray:
    """values / max_value clipped to [0, 1] as float32; NaN -> 1 (shown as the largest error)."""
    values = np.asarray(values)
    if values.ndim != 2:
        raise ValueError(f"error map must be (H, W), got {values.shape}")
    if not (np.isfinite(max_value) and max_value > 0):
        raise ValueError(f"max value must be finite and > 0, got {max_value}")
    t = np.divide(values, np.float32(max_value), dtype=np.float32)
    np.clip(t, 0.0, 1.0, out=t)  # keeps NaN
    nan = np.isnan(t)
    if nan.any():
        t[nan] = 1.0
    return t


_RAMP_STEPS = 1 << 16


@lru_cache(maxsize=None)
def _ramp_table(stops: tuple[float, ...], colours: tuple[tuple[float, float, float], ...]) -> np.ndarray:
    """(_RAMP_STEPS, 3) uint8: the ramp at t = i / (_RAMP_STEPS - 1)."""
    t = np.linspace(0.0, 1.0, _RAMP_STEPS)
    rgb = np.stack([np.interp(t, stops, [c[k] for c in colours]) for k in range(3)], axis=1)
    return np.rint(rgb * 255.0).astype(np.uint8)


def _ramp(t: np.ndarray, stops: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """t in [0, 1] (H, W) float32 -> uint8 (H, W, 3), piecewise-linear between the colour stops.

    A lookup in a 65536-entry table: within 1/65535 of t of the exact ramp (at most one unit of 255
    where the exact value sits that close to a rounding boundary), and exact at the stops.
    """
    table = _ramp_table(tuple(map(float, stops)), tuple(tuple(map(float, c)) for c in colours))
    index = np.multiply(t, np.float32(_RAMP_STEPS - 1), dtype=np.float32)
    np.rint(index, out=index)
    return table[index.astype(np.intp)]
