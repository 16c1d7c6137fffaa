"""Scene textures (lighting maps): their texels, how they are sampled, and their GL textures.

One filtering rule, shared by the GPU (reference and student programs) and the float64 oracle: **bilinear,
repeating, no mipmaps**. A texture of W x H texels has texel (i, j) (column i, row j; row 0 at v = 0, the bottom)
centred at ((i + 0.5) / W, (j + 0.5) / H); a lookup at (u, v) takes x = u W - 0.5, y = v H - 0.5 and blends the
four texels around (x, y), indices wrapping modulo W and H (GL_LINEAR for both filters, GL_REPEAT). Textures
are uploaded as 32-bit float RGB(A), so the GPU filters in float, as the oracle does (in float64).

A PNG's row 0 is its top, so it is v = 1 (`PngTexture`): the image appears upright on a plane seen from +y.
"""

from __future__ import annotations

from functools import lru_cache

import moderngl
import numpy as np

from grader.spec.scene import CheckerTexture, ConstantTexture, PngTexture, TextureSpec

WHITE = ConstantTexture(kind="constant", colour=(1.0, 1.0, 1.0))
"""What a material without a map multiplies its colour by."""


def texture_key(spec: TextureSpec | None, colour: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> str:
    """Identifies texels: a spec (None: white) times a colour."""
    return f"{(spec or WHITE).model_dump_json()}*{tuple(float(c) for c in colour)}"


@lru_cache(maxsize=32)
def _texels_of(spec_json: str, kind: str) -> np.ndarray:
    spec: TextureSpec
    if kind == "constant":
        spec = ConstantTexture.model_validate_json(spec_json)
        return np.asarray(spec.colour, np.float64).reshape(1, 1, 3)
    if kind == "checker":
        spec = CheckerTexture.model_validate_json(spec_json)
        n = spec.squares * spec.texels
        i = np.arange(n) // spec.texels
        odd = (i[None, :] + i[:, None]) % 2  # [row j, column i]
        a, b = (np.asarray(c, np.float64) for c in spec.colours)
        return np.where(odd[..., None] == 1, b, a)
    from grader.imaging.images import load_png

    spec = PngTexture.model_validate_json(spec_json)
    rgb, _ = load_png(spec.file)
    return np.ascontiguousarray(rgb[::-1].astype(np.float64))  # row 0 = v = 0 = the image's bottom


def texels(spec: TextureSpec | None, colour: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> np.ndarray:
    """(H, W, 3) float64 texels of `spec` (None: white) times `colour`; row 0 is v = 0. Read-only."""
    base = _texels_of((spec or WHITE).model_dump_json(), (spec or WHITE).kind)
    out = base * np.asarray(colour, np.float64)
    out.setflags(write=False)
    return out


def sample(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear, repeating lookup of (H, W, 3) `image` at (N, 2) texture coordinates: (N, 3) float64."""
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    h, w = image.shape[:2]
    x = uv[:, 0] * w - 0.5
    y = uv[:, 1] * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    i0, j0 = np.mod(x0.astype(np.int64), w), np.mod(y0.astype(np.int64), h)
    i1, j1 = np.mod(i0 + 1, w), np.mod(j0 + 1, h)
    top = image[j1, i0] * (1 - fx) + image[j1, i1] * fx
    bottom = image[j0, i0] * (1 - fx) + image[j0, i1] * fx
    return bottom * (1 - fy) + top * fy


def gl_texture(ctx: moderngl.Context, image: np.ndarray) -> moderngl.Texture:
    """A float32 RGB GL texture of (H, W, 3) `image` (row 0 = v = 0) with the filtering rule above."""
    h, w = image.shape[:2]
    texture = ctx.texture((w, h), 3, np.ascontiguousarray(image, dtype=np.float32).tobytes(), dtype="f4")
    texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
    texture.repeat_x = texture.repeat_y = True
    return texture


class TextureCache:
    """GL textures by `texture_key`, made on first use on one context and released together."""

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self._textures: dict[str, moderngl.Texture] = {}

    def get(self, spec: TextureSpec | None, colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
            ) -> moderngl.Texture:
        key = texture_key(spec, colour)
        texture = self._textures.get(key)
        if texture is None:
            texture = self._textures[key] = gl_texture(self.ctx, texels(spec, colour))
        return texture

    def release(self) -> None:
        for texture in self._textures.values():
            texture.release()
        self._textures.clear()


__all__ = ["texels", "sample", "gl_texture", "TextureCache", "texture_key", "WHITE"]
