"""Image I/O and false-colour maps for grading reports (pure numpy + Pillow, no GL).

Conventions: float images are (H, W, 3) float32 in display units 0..1 (what an 8-bit framebuffer
shows, already encoded); 8-bit images are (H, W, 3) or (H, W, 4) uint8.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from functools import cache
from pathlib import Path
from typing import IO

import numpy as np
from PIL import Image, UnidentifiedImageError

from grader.core.errors import InputError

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

    Linear in error / max_error (in RAMP_LEVELS steps); white means error >= max_error (display units); NaN
    shows as maximal error.
    """
    return _hot()[_levels(_normalised(error_map, max_error))]


def flip_heatmap(flip_map: np.ndarray) -> np.ndarray:
    """(H, W) FLIP error in 0..1 -> uint8 (H, W, 3) with a magma-like ramp (dark = no error)."""
    return _magma()[_levels(_normalised(flip_map, 1.0))]


def error_heatmap_png(error_map: np.ndarray, max_error: float = 0.25) -> bytes:
    """error_heatmap() as a palette PNG (the same pixels; a third of the data to compress)."""
    return png_bytes(_levels(_normalised(error_map, max_error)), palette=_hot())


def diff_max_error(threshold: float) -> float:
    """The error (display units) a difference image shows as white: 0.25, or 4 tolerances when that is more."""
    return max(0.25, 4 * threshold)


def error_legend_png(threshold: float, width: int = 360) -> bytes:
    """The colour scale of the difference images (error_heatmap_png with diff_max_error(threshold)), labelled:
    black = no difference, the tolerance marked (pixels past it are what cost points), white = the maximum."""
    from PIL import ImageDraw, ImageFont

    max_error = diff_max_error(threshold)
    bar_h, pad = 18, 6
    image = Image.new("RGB", (width + 2 * pad, bar_h + 44), (255, 255, 255))
    ramp = error_heatmap(np.tile(np.linspace(0.0, max_error, width, dtype=np.float32), (bar_h, 1)), max_error)
    image.paste(Image.fromarray(ramp, "RGB"), (pad, pad))
    draw, font = ImageDraw.Draw(image), ImageFont.load_default()
    x = pad + round(threshold / max_error * (width - 1))
    draw.line([(x, pad - 3), (x, pad + bar_h + 2)], fill=(0, 90, 255), width=2)
    y = pad + bar_h + 5
    draw.text((pad, y), "0: same as the reference", fill=(0, 0, 0), font=font)
    right = f">= {max_error:g}"
    draw.text((pad + width - draw.textlength(right, font=font), y), right, fill=(0, 0, 0), font=font)
    draw.text((pad, y + 14), f"blue mark: the tolerance ({threshold * 255:.3g}/255); brighter pixels cost points",
              fill=(0, 0, 0), font=font)
    buffer = io.BytesIO()
    image.save(buffer, format="PNG")
    return buffer.getvalue()


def flip_heatmap_png(flip_map: np.ndarray, text: dict[str, str] | None = None) -> bytes:
    """flip_heatmap() as a palette PNG, with `text` chunks."""
    return png_bytes(_levels(_normalised(flip_map, 1.0)), palette=_magma(), text=text)


def png_bytes(image_u8: np.ndarray, text: dict[str, str] | None = None, palette: np.ndarray | None = None) -> bytes:
    """Encode a uint8 (H, W) grey, (H, W, 3) RGB or (H, W, 4) RGBA image as PNG (deterministic bytes); with
    `palette` ((N, 3) uint8, N <= 256) an (H, W) image is palette indices. `text`: tEXt chunks (png_text).

    Written here rather than by Pillow: every row "Up"-filtered (one numpy subtraction; renders are smooth
    vertically) and zlib level PNG_LEVEL, which takes about half the time of Pillow's level 1 for files of
    the same size (docs/bench.md: PNG encoding is a stage of every grade).
    """
    image_u8 = np.asarray(image_u8)
    if image_u8.dtype != np.uint8:
        raise ValueError(f"png_bytes needs a uint8 image, got {image_u8.dtype}")
    if not (image_u8.ndim == 2 or (image_u8.ndim == 3 and image_u8.shape[2] in (3, 4))):
        raise ValueError(f"png_bytes needs (H, W), (H, W, 3) or (H, W, 4), got {image_u8.shape}")
    height, width = image_u8.shape[:2]
    if height == 0 or width == 0:
        raise ValueError(f"png_bytes needs a non-empty image, got {image_u8.shape}")
    channels = 1 if image_u8.ndim == 2 else image_u8.shape[2]
    chunks = []
    if palette is not None:
        palette = np.asarray(palette)
        if channels != 1 or palette.dtype != np.uint8 or palette.ndim != 2 or palette.shape[1] != 3 \
                or not 1 <= len(palette) <= 256 or int(image_u8.max()) >= len(palette):
            raise ValueError("a palette is (N <= 256, 3) uint8 and the image (H, W) indices below N")
        chunks.append((b"PLTE", palette.tobytes()))
    colour_type = 3 if palette is not None else {1: 0, 3: 2, 4: 6}[channels]
    header = struct.pack(">IIBBBBB", width, height, 8, colour_type, 0, 0, 0)
    for key, value in (text or {}).items():
        chunks.append((b"tEXt", key.encode("latin-1") + b"\0" + value.encode("latin-1")))
    flat = image_u8.reshape(height, width * channels)
    rows = np.empty((height, width * channels + 1), dtype=np.uint8)
    rows[0, 0], rows[1:, 0] = 0, 2  # filter type: none for the first row, Up below it
    rows[0, 1:] = flat[0]
    np.subtract(flat[1:], flat[:-1], out=rows[1:, 1:])  # wraps modulo 256, as PNG's filters do
    chunks.append((b"IDAT", zlib.compress(rows.tobytes(), PNG_LEVEL)))
    out = [b"\x89PNG\r\n\x1a\n", _png_chunk(b"IHDR", header)]
    out += [_png_chunk(tag, data) for tag, data in chunks]
    out.append(_png_chunk(b"IEND", b""))
    return b"".join(out)


def _png_chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)


def png_text(path: str | os.PathLike[str] | IO[bytes]) -> dict[str, str]:
    """The tEXt chunks of a PNG file or file object (those before its image data); {} when it has none or is
    unreadable."""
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
    source: io.BytesIO | str | os.PathLike[str]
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


RAMP_LEVELS = 256
"""Steps of the heatmap colour ramps (what a palette PNG holds)."""


def _levels(t: np.ndarray) -> np.ndarray:
    """t in [0, 1] float32 -> ramp index 0 .. RAMP_LEVELS - 1 (uint8), rounded to nearest."""
    index = np.multiply(t, np.float32(RAMP_LEVELS - 1), dtype=np.float32)
    np.rint(index, out=index)
    return index.astype(np.uint8)


def _ramp(stops: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """(RAMP_LEVELS, 3) uint8: piecewise-linear between the colour stops, read-only."""
    t = np.linspace(0.0, 1.0, RAMP_LEVELS)
    rgb = np.stack([np.interp(t, stops, colours[:, k]) for k in range(3)], axis=1)
    table = np.rint(rgb * 255.0).astype(np.uint8)
    table.flags.writeable = False
    return table


@cache
def _hot() -> np.ndarray:
    return _ramp(_HOT_STOPS, _HOT_RGB)


@cache
def _magma() -> np.ndarray:
    return _ramp(_MAGMA_STOPS, _MAGMA_RGB)
