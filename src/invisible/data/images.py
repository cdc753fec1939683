"""Reading, checking and resizing user images.

Convention: an image is a (3, H, W) float tensor, RGB, 0..255; a batch is (N, 3, H, W).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image, UnidentifiedImageError

from .._checks import InvisibleError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff")
DEFAULT_MAX_PIXELS = 64_000_000


class ImageError(InvisibleError, ValueError):
    """An image file cannot be used; the message names the file and the fix."""


def load_image(path: str | Path, max_pixels: int = DEFAULT_MAX_PIXELS, dtype: torch.dtype = torch.float32,
               ) -> torch.Tensor:
    """Read an image file as (3, H, W) RGB 0..255, float32 (or ``dtype``: ``torch.uint8`` keeps 8 bits,
    a quarter of the memory, for datasets held in memory).

    Grey, palette, CMYK and RGBA images are converted to RGB (alpha is composited over white).

    Raises:
        ImageError: missing, empty, unreadable or corrupt file; or more than ``max_pixels`` pixels.
    """
    path = Path(path)
    if not path.is_file():
        raise ImageError(f"{path}: no such image file")
    if path.stat().st_size == 0:
        raise ImageError(f"{path}: the file is empty; pass a PNG or JPEG image")
    try:
        with Image.open(path) as im:
            w, h = im.size
            if w * h > max_pixels:
                raise ImageError(f"{path}: {w}x{h} is {w * h / 1e6:.0f} MP, above the limit of "
                                 f"{max_pixels / 1e6:.0f} MP; downscale it first or raise --max-pixels")
            if w == 0 or h == 0:
                raise ImageError(f"{path}: image has no pixels ({w}x{h})")
            im.load()
            if im.mode in ("RGBA", "LA", "PA") or (im.mode == "P" and "transparency" in im.info):
                rgba = im.convert("RGBA")
                bg = Image.new("RGBA", rgba.size, (255, 255, 255, 255))
                rgb = Image.alpha_composite(bg, rgba).convert("RGB")
            else:
                rgb = im.convert("RGB")
    except ImageError:
        raise
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise ImageError(f"{path}: not a readable image ({exc}); pass a PNG or JPEG file") from exc
    arr = np.asarray(rgb, dtype=np.uint8)
    return torch.from_numpy(arr.copy()).permute(2, 0, 1).to(dtype)


def save_image(image: torch.Tensor, path: str | Path) -> Path:
    """Write a (3, H, W) float RGB 0..255 image (clamped, rounded) atomically: temp file, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = image.detach().clamp(0, 255).round().byte().permute(1, 2, 0).cpu().numpy()
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    Image.fromarray(arr).save(tmp)
    tmp.replace(path)
    return path


def list_images(folder: str | Path) -> list[Path]:
    """Image files directly in ``folder`` (sorted). Raises ImageError for a missing or empty folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ImageError(f"{folder}: not a folder of images")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ImageError(f"{folder}: holds no images ({', '.join(IMAGE_SUFFIXES)}); "
                         "point to a folder of photos")
    return files


def parse_size(text: str) -> tuple[int, int]:
    """Parse ``HEIGHTxWIDTH`` (e.g. ``368x432``) into (H, W); clear error otherwise."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ImageError(f"size {text!r}: expected HEIGHTxWIDTH in pixels, e.g. 368x432") from None
    if not (16 <= h <= 8192 and 16 <= w <= 8192):
        raise ImageError(f"size {text!r}: each side must be within 16..8192 pixels")
    return h, w


def fit_size(height: int, width: int, size: tuple[int, int], keep_aspect: bool) -> tuple[int, int]:
    """Target (H, W): exactly ``size``, or with ``keep_aspect`` the largest size inside it with the
    image's aspect ratio."""
    if not keep_aspect:
        return size
    scale = min(size[0] / height, size[1] / width)
    return max(16, round(height * scale)), max(16, round(width * scale))


def resize(images: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Resize (N, 3, H, W) or (3, H, W) float images to (H', W') = ``size`` (bilinear, antialiased)."""
    single = images.dim() == 3
    x = images[None] if single else images
    if tuple(x.shape[-2:]) != tuple(size):
        x = F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)
    return x[0] if single else x
