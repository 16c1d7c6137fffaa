"""Image I/O and false-colour maps for grading reports (pure numpy + Pillow, no GL).

Conventions: float images are (H, W, 3) float32 in display units 0..1 (what an 8-bit framebuffer
shows, already encoded); 8-bit images are (H, W, 3) or (H, W, 4) uint8.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from grader.errors import InputError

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
    nan_pixels = np.isnan(rgb).any(axis=2)
    out = np.rint(np.clip(np.nan_to_num(rgb, nan=0.0), 0.0, 1.0) * 255.0).astype(np.uint8)
    out[nan_pixels] = NAN_COLOUR_U8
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


def png_bytes(image_u8: np.ndarray) -> bytes:
    """Encode a uint8 (H, W), (H, W, 3) or (H, W, 4) image as PNG (deterministic bytes)."""
    image_u8 = np.asarray(image_u8)
    if image_u8.dtype != np.uint8:
        raise ValueError(f"png_bytes needs a uint8 image, got {image_u8.dtype}")
    if not (image_u8.ndim == 2 or (image_u8.ndim == 3 and image_u8.shape[2] in (3, 4))):
        raise ValueError(f"png_bytes needs (H, W), (H, W, 3) or (H, W, 4), got {image_u8.shape}")
    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image_u8)).save(buffer, format="PNG")
    return buffer.getvalue()


def save_png(path: str | os.PathLike[str], image_u8: np.ndarray) -> None:
    """Write a uint8 image as a PNG file."""
    Path(path).write_bytes(png_bytes(image_u8))


def load_png(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """Read a PNG -> (rgb float32 (H, W, 3) in [0, 1], coverage bool (H, W)).

    Coverage is alpha > 0 when the PNG has alpha (including palette transparency), else all True.
    16-bit greyscale is scaled by 1/65535. Unreadable or non-PNG files raise InputError(file=path).
    """
    try:
        with Image.open(path) as image:
            if image.format != "PNG":
                raise InputError(f"not a PNG image (found {image.format or 'unknown format'})",
                                 file=str(path))
            image.load()
            return _decode(image)
    except InputError:
        raise
    except (OSError, UnidentifiedImageError, ValueError, Image.DecompressionBombError) as exc:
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
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError(f"error map must be (H, W), got {values.shape}")
    if not (np.isfinite(max_value) and max_value > 0):
        raise ValueError(f"max value must be finite and > 0, got {max_value}")
    return np.clip(np.nan_to_num(values / max_value, nan=1.0), 0.0, 1.0)


def _ramp(t: np.ndarray, stops: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """t in [0, 1] (H, W) -> uint8 (H, W, 3), piecewise-linear between the colour stops."""
    channels = [np.interp(t, stops, colours[:, c]) for c in range(3)]
    return np.rint(np.stack(channels, axis=2) * 255.0).astype(np.uint8)
