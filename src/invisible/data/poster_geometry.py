"""The poster scene's camera and poster geometry: model, view and projection matrices, the projected
poster corners, the filled poster mask and the texture-to-image homography.

This is the math behind the poster dataset (:mod:`invisible.data.poster_scenes`) and the poster attack
(:mod:`invisible.attacks.poster`); it follows the rendering pipeline of the thesis (eqs. 4.9-4.15:
object -> world -> eye -> clip -> NDC -> pixels) and the homography of eq. 4.16.

Convention:
    - Scene units are **centimetres**, in Mitsuba's world frame: y up, the camera looks along -z from
      ``CameraSettings.origin`` (the thesis's table 4.1 ranges, z 0 to -300 and x -100 to 100, are in
      these units: the person moves up to 3 m away and 1 m to each side). anny's frame (metres, Z up,
      the person faces -Y) maps to it by ``(x, y, z)_scene = 100 * (x, z, -y)_anny``, so the person faces
      +z, towards the camera.
    - Rotations about the vertical axis are in degrees, right-handed about +y (positive turns the
      person's front towards +x, the image's right), applied about the person's own vertical axis.
    - The eye frame is OpenGL's (x right, y up, looking down -z); clip space is OpenGL's (NDC in
      [-1, 1]^3). This is the same camera as Mitsuba's ``perspective`` sensor with ``fov_axis="y"``
      and ``to_world = lookat(origin, target, up)``.
    - Pixels: x to the right, y down, origin at the top-left pixel's **corner** (the project's image
      convention); pixel (row i, column j) has its centre at (j + 0.5, i + 0.5).
    - Homographies are (3, 3) and map texture pixels (same corner-origin convention, texture of
      (Ht, Wt) pixels spans [0, Wt] x [0, Ht]) to image pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from .._checks import InvisibleError, check_shape


class PosterGeometryError(InvisibleError, ValueError):
    """A camera, poster or projection setting cannot give a valid poster image."""


@dataclass(frozen=True)
class CameraSettings:
    """The scene camera (Mitsuba ``perspective`` sensor) and film.

    Attributes:
        width, height: film size in pixels (thesis: 432 x 368).
        fov_y_deg: vertical field of view in degrees (thesis: 45 on y).
        origin, target, up: the look-at, in scene centimetres (y up).
        near, far: clip planes in centimetres (only for the projection matrix; no effect on Mitsuba).
    """

    width: int = 432
    height: int = 368
    fov_y_deg: float = 45.0
    origin: tuple[float, float, float] = (0.0, 100.0, 300.0)
    target: tuple[float, float, float] = (0.0, 100.0, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    near: float = 1.0
    far: float = 10_000.0

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16:
            raise PosterGeometryError(f"film must be at least 16x16 pixels, got {self.width}x{self.height}")
        if not 0 < self.fov_y_deg < 180:
            raise PosterGeometryError(f"fov_y_deg must lie in (0, 180) degrees, got {self.fov_y_deg}")
        if not 0 < self.near < self.far:
            raise PosterGeometryError(f"need 0 < near < far, got near={self.near}, far={self.far}")
        if math.dist(self.origin, self.target) == 0:
            raise PosterGeometryError("camera origin and target coincide")


@dataclass(frozen=True)
class PosterSettings:
    """The rectangular poster held in front of the chest.

    Attributes:
        width_cm, height_cm: poster size (default A2 portrait, 42.0 x 59.4 cm).
        centre_height: height of the poster's centre as a fraction of the person's height (0.6: it covers
            the belly and the lower chest; shoulders, head, hands and legs stay visible, so the clean
            renders still show a detectable person).
        gap_cm: distance from the front-most body point within the poster's height band to the poster.
        reflectance: linear RGB albedo of the blank poster in the renders (it is pasted over anyway).
    """

    width_cm: float = 42.0
    height_cm: float = 59.4
    centre_height: float = 0.6
    gap_cm: float = 5.0
    reflectance: tuple[float, float, float] = field(default=(0.6, 0.6, 0.6))

    def __post_init__(self) -> None:
        if not (self.width_cm > 0 and self.height_cm > 0):
            raise PosterGeometryError(f"poster size must be > 0 cm, got {self.width_cm} x {self.height_cm}")


def parse_poster_size(text: str) -> tuple[float, float]:
    """Parse ``HEIGHTxWIDTH`` in cm (e.g. ``59.4x42``, A2 portrait) into (height_cm, width_cm)."""
    try:
        h, w = (float(v) for v in text.lower().split("x"))
    except ValueError:
        raise PosterGeometryError(f"poster size {text!r}: expected HEIGHTxWIDTH in cm, e.g. 59.4x42") \
            from None
    if not (1 <= h <= 500 and 1 <= w <= 500):
        raise PosterGeometryError(f"poster size {text!r}: each side must be within 1..500 cm")
    return h, w


# --- matrices (float64, (4, 4), column vectors: p_out = M @ p_in) ---------------------------------------


def translation(x: float, y: float, z: float) -> torch.Tensor:
    m = torch.eye(4, dtype=torch.float64)
    m[:3, 3] = torch.tensor([x, y, z], dtype=torch.float64)
    return m


def rotation_y(angle_deg: float) -> torch.Tensor:
    """Right-handed rotation about +y by ``angle_deg`` degrees (+z turns towards +x)."""
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    m = torch.eye(4, dtype=torch.float64)
    m[0, 0], m[0, 2], m[2, 0], m[2, 2] = c, s, -s, c
    return m


def model_matrix(x: float, z: float, rotation_deg: float, local: torch.Tensor | None = None) -> torch.Tensor:
    """world_from_object (4, 4): ``T(x, 0, z) @ R_y(rotation) @ local`` (centimetres, degrees).

    ``local`` places the object in the person's own frame (e.g. the poster in front of the chest); the
    whole group (person + poster) then turns about the person's vertical axis and moves by (x, 0, z).
    """
    m = translation(x, 0.0, z) @ rotation_y(rotation_deg)
    return m if local is None else m @ local


def view_matrix(camera: CameraSettings) -> torch.Tensor:
    """eye_from_world (4, 4): OpenGL look-at (eye x right, y up, looking down -z)."""
    eye = torch.tensor(camera.origin, dtype=torch.float64)
    forward = torch.tensor(camera.target, dtype=torch.float64) - eye
    forward = forward / forward.norm()
    right = torch.linalg.cross(forward, torch.tensor(camera.up, dtype=torch.float64))
    if right.norm() < 1e-12:
        raise PosterGeometryError("camera up is parallel to the viewing direction")
    right = right / right.norm()
    up = torch.linalg.cross(right, forward)
    m = torch.eye(4, dtype=torch.float64)
    m[0, :3], m[1, :3], m[2, :3] = right, up, -forward
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def projection_matrix(camera: CameraSettings) -> torch.Tensor:
    """clip_from_eye (4, 4): OpenGL perspective with the vertical fov and the film's aspect ratio."""
    f = 1.0 / math.tan(math.radians(camera.fov_y_deg) / 2)
    aspect = camera.width / camera.height
    n, fa = camera.near, camera.far
    m = torch.zeros(4, 4, dtype=torch.float64)
    m[0, 0], m[1, 1] = f / aspect, f
    m[2, 2], m[2, 3] = (fa + n) / (n - fa), 2 * fa * n / (n - fa)
    m[3, 2] = -1.0
    return m


def viewport_matrix(camera: CameraSettings) -> torch.Tensor:
    """pix_from_ndc (3, 3): NDC x, y in [-1, 1] (y up) -> pixels (x right, y down, corner origin)."""
    w, h = camera.width, camera.height
    return torch.tensor([[w / 2, 0, w / 2], [0, -h / 2, h / 2], [0, 0, 1]], dtype=torch.float64)


def project_points(
    points: torch.Tensor, world_from_object: torch.Tensor, camera: CameraSettings
) -> torch.Tensor:
    """Project (..., 3) object points (centimetres) to (..., 2) image pixels (x right, y down).

    Raises :class:`PosterGeometryError` when a point lies behind the near plane (it has no image).
    """
    check_shape(world_from_object, (4, 4), "world_from_object")
    p = torch.cat([points.double(), torch.ones_like(points[..., :1], dtype=torch.float64)], -1)  # (..., 4)
    clip_from_object = projection_matrix(camera) @ view_matrix(camera) @ world_from_object.double()
    clip = p @ clip_from_object.T  # (..., 4)
    if bool((clip[..., 3] <= camera.near * 0.5).any()):
        raise PosterGeometryError("a poster corner lies behind the camera; move the scene in front of it")
    ndc = clip[..., :2] / clip[..., 3:4]
    pix = torch.cat([ndc, torch.ones_like(ndc[..., :1])], -1) @ viewport_matrix(camera).T
    return pix[..., :2]


def poster_local_corners(poster: PosterSettings) -> torch.Tensor:
    """(4, 3) corners of the poster in its own frame (centred, in the z = 0 plane, facing +z), cm.

    Order: top-left, top-right, bottom-right, bottom-left as seen from the front; the texture's
    top-left pixel corner maps to the first.
    """
    hw, hh = poster.width_cm / 2, poster.height_cm / 2
    return torch.tensor([[-hw, hh, 0.0], [hw, hh, 0.0], [hw, -hh, 0.0], [-hw, -hh, 0.0]], dtype=torch.float64)


def texture_corners(texture_size: tuple[int, int]) -> torch.Tensor:
    """(4, 2) corners of a (Ht, Wt) texture in its pixels (corner origin): TL, TR, BR, BL."""
    ht, wt = texture_size
    return torch.tensor([[0.0, 0.0], [wt, 0.0], [wt, ht], [0.0, ht]], dtype=torch.float64)


# --- mask and homography ---------------------------------------------------------------------------


def fill_polygon(corners: torch.Tensor, size: tuple[int, int], supersample: int = 1) -> torch.Tensor:
    """Fill a convex polygon (K, 2) in pixels (x right, y down, corner origin) into an (H, W) mask.

    A pixel is inside when its centre is (``supersample=1``, a 0/1 mask), or it gets the fraction of its
    ``supersample`` x ``supersample`` sub-pixel centres that are (a coverage in 0..1).
    """
    check_shape(corners, ("K", 2), "corners")
    h, w = size
    s = int(supersample)
    if s < 1:
        raise PosterGeometryError(f"supersample must be >= 1, got {supersample}")
    c = corners.double()
    offs = (torch.arange(s, dtype=torch.float64) + 0.5) / s
    ys = (torch.arange(h, dtype=torch.float64)[:, None] + offs[None]).reshape(-1)
    xs = (torch.arange(w, dtype=torch.float64)[:, None] + offs[None]).reshape(-1)
    py, px = torch.meshgrid(ys, xs, indexing="ij")  # (H*s, W*s)
    nxt = c.roll(-1, dims=0)
    cross = (nxt[:, 0, None, None] - c[:, 0, None, None]) * (py[None] - c[:, 1, None, None]) - (
        nxt[:, 1, None, None] - c[:, 1, None, None]
    ) * (px[None] - c[:, 0, None, None])  # (K, H*s, W*s)
    inside = (cross >= 0).all(0) | (cross <= 0).all(0)
    return inside.double().reshape(h, s, w, s).mean(dim=(1, 3)).float()


def homography_from_corners(src: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
    """The (3, 3) homography H with ``dst ~ H @ src`` for four point pairs (4, 2) (float64).

    Solves the 8x8 linear system of eq. 4.16 with kornia's ``get_perspective_transform``.
    """
    from kornia.geometry.transform import get_perspective_transform

    check_shape(src, (4, 2), "src corners")
    check_shape(dst, (4, 2), "dst corners")
    h = get_perspective_transform(src.double()[None], dst.double()[None])[0]
    if not torch.isfinite(h).all() or abs(float(torch.linalg.det(h))) < 1e-12:
        raise PosterGeometryError("the corners are degenerate (three of them collinear): no homography")
    return h / h[2, 2]


def apply_homography(h: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Map (..., 2) points by a (3, 3) homography (with the perspective division)."""
    p = torch.cat([points.to(h.dtype), torch.ones_like(points[..., :1], dtype=h.dtype)], -1) @ h.T
    return p[..., :2] / p[..., 2:3]


@dataclass(frozen=True)
class PosterView:
    """The poster of one scene as the camera sees it.

    Attributes:
        corners: (4, 2) projected corners in image pixels (TL, TR, BR, BL of the texture).
        world_from_poster: (4, 4) the poster's model matrix (poster frame -> scene centimetres).
    """

    corners: torch.Tensor
    world_from_poster: torch.Tensor

    def mask(self, camera: CameraSettings, supersample: int = 1) -> torch.Tensor:
        """(H, W) filled poster mask (see :func:`fill_polygon`)."""
        return fill_polygon(self.corners, (camera.height, camera.width), supersample)

    def homography(self, texture_size: tuple[int, int]) -> torch.Tensor:
        """(3, 3) image_pix_from_texture_pix for a texture of ``texture_size`` = (Ht, Wt)."""
        return homography_from_corners(texture_corners(texture_size), self.corners)


def poster_view(
    camera: CameraSettings,
    poster: PosterSettings,
    x: float,
    z: float,
    rotation_deg: float,
    poster_centre: tuple[float, float],
) -> PosterView:
    """Project the poster of a scene.

    Args:
        x, z: the group's translation in centimetres; rotation_deg: about the person's vertical axis.
        poster_centre: (height, forward offset) of the poster's centre in the person's frame, cm.
    """
    local = translation(0.0, poster_centre[0], poster_centre[1])
    m = model_matrix(x, z, rotation_deg, local)
    return PosterView(project_points(poster_local_corners(poster), m, camera), m)


__all__ = [
    "CameraSettings",
    "PosterGeometryError",
    "PosterSettings",
    "PosterView",
    "apply_homography",
    "fill_polygon",
    "homography_from_corners",
    "model_matrix",
    "parse_poster_size",
    "poster_local_corners",
    "poster_view",
    "project_points",
    "projection_matrix",
    "rotation_y",
    "texture_corners",
    "translation",
    "view_matrix",
    "viewport_matrix",
]
