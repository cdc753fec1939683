"""The poster attack: one texture, warped into every scene by its homography and pasted over the poster.

The image formation is ``images = (1 - mask) * scene + mask * warp(texture, H)`` (thesis section 4.4): the
texture (1, 3, Ht, Wt) in 0..255 is the only parameter, ``H`` is each sample's (3, 3) homography from
texture pixels to image pixels (:mod:`invisible.data.poster_geometry`, saved per sample by
:mod:`invisible.data.poster_scenes`) and ``mask`` is the projected poster. It plugs into the shared loop
(:func:`invisible.attacks.loop.optimise`) as a :class:`~invisible.attacks.loop.Formation`, with a suppression
loss from :mod:`invisible.attacks.losses` (heat maps + PAFs, or PAFs only) and Adam.

Convention:
    - Images and the texture are float RGB in 0..255; masks (B, 1, H, W) in 0..1.
    - Homographies map pixel coordinates with the origin at the top-left pixel's **corner** (the project's
      convention; a texture of (Ht, Wt) pixels spans [0, Wt] x [0, Ht]). kornia's ``warp_perspective``
      puts pixel centres on integers; :func:`to_kornia` converts (``T(-1/2) @ H @ T(+1/2)``).
    - Interpolation: ``bilinear`` or ``nearest`` (the thesis compares both); samples outside the texture
      take the nearest border texel, so a poster's edge never blends with black.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import nn

from .._checks import InvisibleError, ShapeError, check_choice, check_images, check_shape
from .loop import Batch, Formation
from .losses import PoseLoss

INTERPOLATIONS = ("bilinear", "nearest")
POSTER_LOSSES = {"heat_paf": PoseLoss("suppress", part="all"), "paf": PoseLoss("suppress", part="pafs")}
"""The study's two losses: suppression L2 of heat maps (background excluded) + PAFs, or PAFs only."""


def poster_loss(name: str, margin: float = 0.0) -> PoseLoss:
    """One of :data:`POSTER_LOSSES`, with a hinge ``margin`` in map units (0 = the thesis's plain L2)."""
    check_choice(name, tuple(POSTER_LOSSES), "poster loss")
    return replace(POSTER_LOSSES[name], margin=float(margin))


def to_kornia(homographies: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) homographies in corner-origin pixels -> kornia's (integer pixel centres) convention."""
    check_shape(homographies, ("B", 3, 3), "homographies")
    shift = torch.eye(3, dtype=homographies.dtype, device=homographies.device)
    unshift = shift.clone()
    shift[:2, 2], unshift[:2, 2] = -0.5, 0.5
    return shift @ homographies @ unshift


def warp_texture(
    texture: torch.Tensor, homographies: torch.Tensor, size: tuple[int, int], mode: str = "bilinear"
) -> torch.Tensor:
    """Warp a texture into images: (1 or B, C, Ht, Wt) -> (B, C, H, W) (differentiable in the texture).

    Args:
        homographies: (B, 3, 3) image_pix_from_texture_pix, corner-origin pixels.
        size: (H, W) of the images.
        mode: ``bilinear`` or ``nearest``.
    """
    from kornia.geometry.transform import warp_perspective

    check_choice(mode, INTERPOLATIONS, "interpolation")
    check_shape(texture, ("N", "C", "Ht", "Wt"), "texture")
    b = homographies.shape[0]
    if texture.shape[0] not in (1, b):
        raise ShapeError(f"texture: batch {texture.shape[0]} must be 1 or {b} (one per homography)")
    src = texture.expand(b, -1, -1, -1) if texture.shape[0] == 1 else texture
    m = to_kornia(homographies.to(dtype=texture.dtype, device=texture.device))
    return warp_perspective(
        src, m, (int(size[0]), int(size[1])), mode=mode, padding_mode="border", align_corners=True
    )


def paste(images: torch.Tensor, overlay: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``(1 - mask) * images + mask * overlay``; all (B, C, H, W), mask (B or 1, 1, H, W) in 0..1."""
    if mask.dim() != 4 or mask.shape[1] != 1 or mask.shape[-2:] != images.shape[-2:]:
        raise ShapeError(
            f"mask: expected (B, 1, {images.shape[2]}, {images.shape[3]}), got {tuple(mask.shape)}"
        )
    m = mask.to(images)
    return images * (1 - m) + overlay * m


def compose_poster(
    images: torch.Tensor,
    texture: torch.Tensor,
    homographies: torch.Tensor,
    masks: torch.Tensor,
    mode: str = "bilinear",
) -> torch.Tensor:
    """Paste the warped texture over each scene's poster: (B, 3, H, W) 0..255 (see the module docstring)."""
    check_images(images)
    warped = warp_texture(texture, homographies, tuple(images.shape[-2:]), mode)
    return paste(images, warped, masks)


@dataclass(frozen=True)
class EOTSettings:
    """Expectation over transformation on the pasted poster (optional; all off by default).

    Per sample, drawn from ``batch["seed"]``: ``poster * contrast + brightness + noise`` with contrast
    uniform in [1 - contrast, 1 + contrast] (about 127.5), brightness uniform in [-brightness, brightness]
    and Gaussian noise of std ``noise``, all in 0..255 units; the result is clamped to 0..255.

    Geometric (the print slides, grows and turns on the poster board): before the warp, texel coordinates
    go through ``T(shift) T(c) R(rotation) S(scale) T(-c)`` about the texture centre ``c``, with the shift
    uniform in ``[-shift, shift]`` of the texture's width and height, the scale factor uniform in
    ``[1 - scale, 1 + scale]`` and the in-plane rotation uniform in ``[-rotation, rotation]`` degrees. The
    mask stays the poster's; where the moved print leaves the board, its border texels fill in.
    """

    brightness: float = 0.0
    contrast: float = 0.0
    noise: float = 0.0
    shift: float = 0.0
    scale: float = 0.0
    rotation: float = 0.0

    def __post_init__(self) -> None:
        if min(self.brightness, self.contrast, self.noise, self.shift, self.scale, self.rotation) < 0 \
                or self.contrast >= 1 or self.scale >= 1 or self.shift > 0.5:
            raise InvisibleError(
                f"EOT ranges must be >= 0 (contrast < 1, scale < 1, shift <= 0.5), got {self}"
            )

    @property
    def active(self) -> bool:
        return self.brightness > 0 or self.contrast > 0 or self.noise > 0

    @property
    def geometric(self) -> bool:
        return self.shift > 0 or self.scale > 0 or self.rotation > 0

    def texture_jitter(self, batch: int, texture_size: tuple[int, int], seed: int) -> torch.Tensor:
        """(batch, 3, 3) float64 maps of texel coordinates (corner-origin pixels of a ``texture_size`` =
        (Ht, Wt) texture), seeded by ``seed``; identities when no geometric range is set. Built with
        kornia's ``get_affine_matrix2d``: ``T(shift) T(c) R(angle) S(scale) T(-c)``."""
        from kornia.geometry.transform import get_affine_matrix2d

        ht, wt = (float(v) for v in texture_size)
        g = torch.Generator().manual_seed(int(seed) + 104_729)  # not the photometric draws
        u = torch.rand(batch, 4, generator=g, dtype=torch.float64) * 2 - 1
        shift = u[:, :2] * self.shift * torch.tensor([wt, ht], dtype=torch.float64)
        centre = torch.tensor([[wt / 2, ht / 2]], dtype=torch.float64).expand(batch, 2)
        scale = (1 + u[:, 2:3] * self.scale).expand(batch, 2)
        return get_affine_matrix2d(shift, centre, scale, u[:, 3] * self.rotation)

    def apply(self, poster: torch.Tensor, seed: int) -> torch.Tensor:
        """Transform warped posters (B, 3, H, W) 0..255 with random draws seeded by ``seed``."""
        if not self.active:
            return poster
        g = torch.Generator().manual_seed(int(seed))
        b = poster.shape[0]
        shape = (b, 1, 1, 1)
        c = 1 + self.contrast * (torch.rand(shape, generator=g) * 2 - 1)
        br = self.brightness * (torch.rand(shape, generator=g) * 2 - 1)
        out = (poster - 127.5) * c.to(poster) + 127.5 + br.to(poster)
        if self.noise > 0:
            out = out + self.noise * torch.randn(poster.shape, generator=g).to(poster)
        return out.clamp(0, 255)


class PosterTexture(Formation):
    """The poster attack's parameters and image formation.

    Args:
        texture_size: (Ht, Wt) texture pixels: the optimised resolution. It may differ from the texture
            size the data's homographies map from (a batch's ``"texture_h"``/``"texture_w"``, 128 x 128 for
            :class:`~invisible.data.poster_scenes.PosterScenes`): the homographies are then rescaled, so the
            same poster is printed from a coarser or finer image. A texture near the poster's size in
            the image (tens of pixels) generalises much better than a finer one (``docs/STATUS.md``, #7).
        mode: ``bilinear`` or ``nearest`` warp interpolation.
        init: ``grey`` (127.5 everywhere) or ``uniform`` (uniform 0..255 noise from ``generator``).
        eot: optional :class:`EOTSettings`, applied in training (``self.training``) only.

    A batch needs ``"image"`` (B, 3, H, W), ``"mask"`` (B, 1, H, W) and ``"homography"`` (B, 3, 3).
    """

    def __init__(
        self,
        texture_size: tuple[int, int] = (128, 128),
        mode: str = "bilinear",
        init: str = "grey",
        eot: EOTSettings | None = None,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        check_choice(mode, INTERPOLATIONS, "interpolation")
        check_choice(init, ("grey", "uniform"), "texture init")
        ht, wt = (int(v) for v in texture_size)
        if min(ht, wt) < 2:
            raise ShapeError(f"texture_size: expected at least 2x2 pixels, got {texture_size}")
        if init == "grey":
            tex = torch.full((1, 3, ht, wt), 127.5)
        else:
            tex = torch.rand((1, 3, ht, wt), generator=generator) * 255
        self.texture = nn.Parameter(tex)
        self.mode = mode
        self.eot = eot or EOTSettings()

    def forward(self, batch: Batch) -> torch.Tensor:
        for key in ("image", "mask", "homography"):
            if key not in batch:
                raise ShapeError(
                    f"a poster batch needs {key!r} (use invisible.data.poster_scenes.PosterScenes)"
                )
        images = batch["image"]
        check_images(images)
        hom = self.homographies(batch)
        seed = int(batch.get("seed", 0))
        if self.training and self.eot.geometric:
            hom = hom @ self.eot.texture_jitter(hom.shape[0], tuple(self.texture.shape[-2:]), seed).to(hom)
        warped = warp_texture(self.texture, hom, tuple(images.shape[-2:]), self.mode)
        if self.training and self.eot.active:
            warped = self.eot.apply(warped, seed)
        return paste(images, warped, batch["mask"])

    def homographies(self, batch: Batch) -> torch.Tensor:
        """(B, 3, 3) image pixels from this texture's pixels: the batch's homographies, rescaled when the
        data's texture size (``"texture_h"``, ``"texture_w"``) differs from this texture's."""
        hom = batch["homography"]
        if "texture_h" not in batch or "texture_w" not in batch:
            return hom
        ht, wt = self.texture.shape[-2:]
        data_h = torch.as_tensor(batch["texture_h"], dtype=hom.dtype, device=hom.device).reshape(-1)
        data_w = torch.as_tensor(batch["texture_w"], dtype=hom.dtype, device=hom.device).reshape(-1)
        if bool((data_h == ht).all() and (data_w == wt).all()):
            return hom
        scale = torch.zeros(hom.shape[0], 3, 3, dtype=hom.dtype, device=hom.device)
        scale[:, 0, 0], scale[:, 1, 1], scale[:, 2, 2] = data_w / wt, data_h / ht, 1.0
        return hom @ scale  # corner-origin pixels: texel (u, v) of this texture is (u * Wd / Wt, ...) there

    @torch.no_grad()
    def project_(self) -> None:
        self.texture.clamp_(0, 255)

    @torch.no_grad()
    def size(self) -> dict[str, float]:
        t = self.texture
        return {"texture_mean": float(t.mean()), "texture_std": float(t.std())}


__all__ = [
    "INTERPOLATIONS",
    "POSTER_LOSSES",
    "EOTSettings",
    "PosterTexture",
    "compose_poster",
    "paste",
    "poster_loss",
    "to_kornia",
    "warp_texture",
]
