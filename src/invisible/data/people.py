"""Rendered people: anny bodies dressed in a T-shirt and trousers, posed, lit and placed in a room.

``create_people_dataset(out, count)`` writes, per sample ``i`` (``{i:05d}``):
    - ``images/{i}.png``: the render, (H, W) = ``image_size`` (default 368 x 432, the network's size);
    - ``masks/{i}.png``: the visible T-shirt (white), straight from the rasteriser's mesh ids;
    - ``labels/{i}.png``: per-pixel labels (0 background, 1 skin, 2 T-shirt, 3 trousers, 4 hair);
    - ``meta/{i}.json``: the sample's draws (person, pose, yaw, position, camera, light, background),
      the 18 OpenPose keypoints in pixels with visibility, the person's box and height in pixels
      (written last: a sample is complete when its meta file exists, which is how a rerun resumes);
and once ``config.yaml``, ``log.txt`` and ``split.json`` (a seeded 9:1 train/test split).

Every sample is drawn from its own ``torch.Generator`` seeded by ``(seed, index)``, so sample ``i``
never depends on ``count`` or on what was rendered before: the dataset is deterministic by seed and a
rerun resumes or extends it.

Convention:
    World: metres, anny's frame (Z up, the person faces -Y); the floor is z = 0. Yaw in degrees turns
    the person to their left (counter-clockwise seen from above); yaw 0 faces the camera, which stands
    on -Y (``invisible.render.orbit_eye``'s azimuth 0). Pixels: x right, y down, origin at the
    top-left pixel's corner. Images (3, H, W) float RGB 0..255; colours of meshes RGB 0..1.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from .._checks import InvisibleError
from ..bodies import (
    BodyModel,
    Person,
    body_colors,
    library_poses,
    load_body_model,
    openpose18_keypoints,
    phenotype_tensor,
    pose_bodies,
    pose_names,
    random_poses,
    sample_people,
    trousers,
    tshirt,
)
from ..bodies.poses import POSE_JOINTS

__all__ = [
    "LABELS",
    "PeopleDatasetConfig",
    "PeopleDatasetError",
    "PeopleDatasetReport",
    "RenderedPeople",
    "RenderedView",
    "View",
    "create_people_dataset",
    "draw_view",
    "hair_mesh",
    "render_view",
    "room_meshes",
]

LABELS: tuple[str, ...] = ("background", "skin", "tshirt", "trousers", "hair")
"""Per-pixel label values of ``labels/*.png`` (index = value)."""
TEST_FRACTION = 0.1


class PeopleDatasetError(InvisibleError, ValueError):
    """A people dataset setting or folder cannot be used; the message says why and what to do."""


@dataclass
class PeopleDatasetConfig:
    """How to draw and render the samples of a rendered people dataset (all ranges uniform)."""

    image_size: tuple[int, int] = (368, 432)
    """(H, W) of the images in pixels (368 x 432 is the network's input; 512 x 512 also common)."""
    seed: int = 0
    """Seed of every random draw; sample i uses ``torch.Generator().manual_seed(seed * 1000003 + i)``."""
    people_seed: int = 0
    """Seed of the ten people (:func:`invisible.bodies.ten_people`)."""
    num_people: int = 10
    """How many distinct people to draw from."""
    random_pose_fraction: float = 0.5
    """Fraction of samples with a random plausible pose; the others take a library pose."""
    pose_spread: float = 0.08
    """Noise of the random poses as a fraction of each joint's range (``invisible.bodies.random_poses``)."""
    poses: tuple[str, ...] = ()
    """Library poses to draw from (empty: the whole library)."""
    yaw_deg: tuple[float, float] = (-35.0, 35.0)
    """Rotation of the person about the vertical axis, degrees (0 faces the camera)."""
    position_m: tuple[float, float] = (-0.5, 0.5)
    """Sideways position of the person on the floor, metres."""
    distance_m: tuple[float, float] = (3.0, 5.5)
    """Camera distance from the person, metres."""
    camera_height_m: tuple[float, float] = (0.9, 1.8)
    """Camera height above the floor, metres (it looks at the person's middle)."""
    fov_deg: float = 45.0
    """Vertical field of view, degrees."""
    ambient: tuple[float, float] = (0.45, 0.65)
    """Ambient light intensity."""
    diffuse: tuple[float, float] = (0.3, 0.5)
    """Directional light intensity."""
    backgrounds: str | None = None
    """A folder of background images (resized to cover the image); None: procedural rooms."""
    resolve_folds: bool = True
    """Push garment vertices caught in skin folds out of the body (see ``Garment.vertices``)."""

    def __post_init__(self) -> None:
        h, w = self.image_size
        if int(h) < 64 or int(w) < 64:
            raise PeopleDatasetError(
                f"image_size: expected (H, W) of at least 64 pixels, got {self.image_size}"
            )
        self.image_size = (int(h), int(w))
        if not 0.0 <= self.random_pose_fraction <= 1.0:
            raise PeopleDatasetError(
                f"random_pose_fraction: expected a value in [0, 1], got {self.random_pose_fraction}"
            )
        if not 1 <= self.num_people <= 100:
            raise PeopleDatasetError(f"num_people: expected 1..100 people, got {self.num_people}")
        unknown = [p for p in self.poses if p not in pose_names()]
        if unknown:
            raise PeopleDatasetError(f"poses: unknown {unknown}; valid: {', '.join(pose_names())}")
        for name in ("yaw_deg", "position_m", "distance_m", "camera_height_m", "ambient", "diffuse"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise PeopleDatasetError(f"{name}: expected (low, high) with low <= high, got {(lo, hi)}")
        if self.distance_m[0] <= 0.5:
            raise PeopleDatasetError(
                f"distance_m: the camera must stay more than 0.5 m away, got {self.distance_m}"
            )
        if self.backgrounds is not None and not Path(self.backgrounds).is_dir():
            raise PeopleDatasetError(f"backgrounds: {self.backgrounds} is not a folder of images")


@dataclass(frozen=True)
class View:
    """The random draws of one sample (everything needed to render it again).

    Attributes:
        index: sample index; seed: the generator seed it was drawn with.
        person: index into the dataset's people; pose: library pose name or ``"random"``.
        angles: (J, 3) anatomical angles in degrees (yaw not included).
        yaw_deg: turn of the person about the vertical axis; position_m: (x, y) on the floor.
        distance_m, camera_height_m, camera_azimuth_deg: camera placement around the person.
        light_direction: towards the light (world); ambient, diffuse: intensities.
        background: ``"room"`` or an image file name; room_seed: seed of the procedural room.
    """

    index: int
    seed: int
    person: int
    pose: str
    angles: tuple[tuple[float, float, float], ...]
    yaw_deg: float
    position_m: tuple[float, float]
    distance_m: float
    camera_height_m: float
    camera_azimuth_deg: float
    light_direction: tuple[float, float, float]
    ambient: float
    diffuse: float
    background: str
    room_seed: int


def _uniform(g: torch.Generator, lo: float, hi: float) -> float:
    return float(lo + (hi - lo) * torch.rand((), generator=g, dtype=torch.float64))


def draw_view(config: PeopleDatasetConfig, index: int, background_files: tuple[str, ...] = ()) -> View:
    """The draws of sample ``index`` (deterministic in ``config.seed`` and ``index`` only)."""
    seed = int(config.seed) * 1000003 + int(index)
    g = torch.Generator().manual_seed(seed)
    person = int(torch.randint(config.num_people, (), generator=g))
    names = config.poses or tuple(n for n in pose_names())
    if float(torch.rand((), generator=g)) < config.random_pose_fraction:
        pose = "random"
        angles = random_poses(1, g, spread=config.pose_spread, dtype=torch.float64)[0]
    else:
        pose = names[int(torch.randint(len(names), (), generator=g))]
        angles = library_poses([pose], dtype=torch.float64)[0][0]
    yaw = _uniform(g, *config.yaw_deg)
    pos = (_uniform(g, *config.position_m), _uniform(g, -0.3, 0.3))
    dist = _uniform(g, *config.distance_m)
    cam_h = _uniform(g, *config.camera_height_m)
    az = _uniform(g, -10.0, 10.0)
    la, le = math.radians(_uniform(g, -60.0, 60.0)), math.radians(_uniform(g, 20.0, 70.0))
    light = (math.sin(la) * math.cos(le), -math.cos(la) * math.cos(le), math.sin(le))
    ambient, diffuse = _uniform(g, *config.ambient), _uniform(g, *config.diffuse)
    room_seed = int(torch.randint(2**31 - 1, (), generator=g))
    background = "room"
    if background_files:
        background = background_files[int(torch.randint(len(background_files), (), generator=g))]
    return View(
        int(index),
        seed,
        person,
        pose,
        tuple(tuple(float(x) for x in row) for row in angles.tolist()),
        yaw,
        pos,
        dist,
        cam_h,
        az,
        light,
        ambient,
        diffuse,
        background,
        room_seed,
    )


# --- procedural rooms ------------------------------------------------------------------------------


def _noise(g: torch.Generator, h: int, w: int, scale: int) -> torch.Tensor:
    """Smooth noise (h, w) in about [-1, 1]: bilinear upsampling of a coarse random grid."""
    coarse = torch.rand(1, 1, max(2, h // scale), max(2, w // scale), generator=g) * 2 - 1
    return torch.nn.functional.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=True)[0, 0]


def _floor_texture(g: torch.Generator, size: int = 256) -> torch.Tensor:
    """Wooden planks or tiles, (3, size, size) RGB 0..1, covering 8 x 8 m."""
    base = torch.rand(3, generator=g) * 0.35 + torch.tensor([0.35, 0.25, 0.15])
    yy, xx = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    if float(torch.rand((), generator=g)) < 0.6:  # planks: 16 strips across, random shade per strip
        strip = (xx * 16) // size
        shade = (torch.rand(16, generator=g) * 0.3 - 0.15)[strip]
        grain = 0.05 * torch.sin(yy.float() * 0.9 + 3 * _noise(g, size, size, 32))
        seam = ((xx * 16) % size < 3).float() * -0.25
        tex = base[:, None, None] * (1 + shade + grain + seam)
    else:  # tiles: a grout grid every 1/10 of the texture
        tile = torch.rand(3, generator=g) * 0.5 + 0.4
        grout = (((xx * 10) % size < 4) | ((yy * 10) % size < 4)).float()
        tex = tile[:, None, None] * (1 - 0.5 * grout) * (1 + 0.06 * _noise(g, size, size, 8))
    return tex.clamp(0, 1)


def _wall_texture(g: torch.Generator, size: int = 256) -> torch.Tensor:
    """A painted wall with a few framed rectangles (pictures, doors, windows), (3, size, size) RGB 0..1."""
    paint = torch.rand(3, generator=g) * 0.45 + 0.45
    tex = paint[:, None, None] * (1 + 0.04 * _noise(g, size, size, 16)).expand(3, size, size).clone()
    tex[:, int(size * 0.9) :] *= 0.7  # skirting board
    for _ in range(int(torch.randint(1, 5, (), generator=g))):
        w, h = (torch.rand(2, generator=g) * 0.22 + 0.08).tolist()
        x, y = (
            float(torch.rand((), generator=g)) * (1 - w),
            float(torch.rand((), generator=g)) * (0.7 - h) + 0.1,
        )
        c0, c1, r0, r1 = int(x * size), int((x + w) * size), int(y * size), int((y + h) * size)
        colour = torch.rand(3, 1, 1, generator=g)
        tex[:, r0:r1, c0:c1] = 0.15 * paint[:, None, None]  # frame
        b = max(2, (c1 - c0) // 12)
        tex[:, r0 + b : r1 - b, c0 + b : c1 - b] = colour * (
            1 + 0.2 * _noise(g, r1 - r0 - 2 * b, c1 - c0 - 2 * b, 6)
        )
    return tex.clamp(0, 1)


def room_meshes(seed: int, centre: tuple[float, float] = (0.0, 0.0), dtype: torch.dtype = torch.float32):
    """A procedural room around ``centre`` (x, y): a floor 8 m wide at z = 0, three 3 m walls (behind
    the person at +Y and both sides) and a ceiling, with procedural textures. Returns render meshes."""
    from ..render import Material, Mesh

    g = torch.Generator().manual_seed(int(seed))
    cx, cy = centre
    back = cy + 1.5 + 2.0 * float(torch.rand((), generator=g))
    half, top = 4.0, 3.0
    # (origin, u edge, v edge) of each rectangle; grids of cells so that the near-plane culling of the
    # renderer only drops the cells behind the camera.
    rects = {
        "floor": ((cx - half, cy - half, 0.0), (2 * half, 0.0, 0.0), (0.0, back - cy + half, 0.0)),
        "back": ((cx - half, back, 0.0), (2 * half, 0.0, 0.0), (0.0, 0.0, top)),
        "left": ((cx - half, cy - half, 0.0), (0.0, back - cy + half, 0.0), (0.0, 0.0, top)),
        "right": ((cx + half, back, 0.0), (0.0, -(back - cy + half), 0.0), (0.0, 0.0, top)),
        "ceiling": ((cx - half, back, top), (2 * half, 0.0, 0.0), (0.0, -(back - cy + half), 0.0)),
    }
    n = 12
    t = torch.linspace(0.0, 1.0, n + 1, dtype=dtype)
    uu, vv = torch.meshgrid(t, t, indexing="xy")
    uvs = torch.stack([uu.reshape(-1), vv.reshape(-1)], 1)
    ids = torch.arange((n + 1) * (n + 1)).reshape(n + 1, n + 1)
    a, b, c, d = ids[:-1, :-1], ids[:-1, 1:], ids[1:, 1:], ids[1:, :-1]
    faces = torch.cat([torch.stack([a, b, c], -1).reshape(-1, 3), torch.stack([a, c, d], -1).reshape(-1, 3)])
    matte = Material(specular=(0.0, 0.0, 0.0))
    meshes = []
    for name, (o, eu, ev) in rects.items():
        o, eu, ev = (torch.tensor(x, dtype=dtype) for x in (o, eu, ev))
        verts = o + uvs[:, :1] * eu + uvs[:, 1:] * ev
        if name == "floor":
            tex = _floor_texture(g)
        elif name == "ceiling":
            tex = (torch.rand(3, generator=g) * 0.1 + 0.85)[:, None, None].expand(3, 4, 4)
        else:
            tex = _wall_texture(g)
        meshes.append(Mesh(verts, faces, uvs=uvs, texture=tex.to(dtype), material=matte))
    return meshes


def _background_image(path: Path, size: tuple[int, int]) -> torch.Tensor:
    """(1, 3, H, W) RGB 0..255: the image resized to cover (H, W), centre-cropped."""
    from .images import load_image

    img = load_image(path)[None]
    h, w = size
    s = max(h / img.shape[2], w / img.shape[3])
    img = torch.nn.functional.interpolate(
        img,
        size=(max(h, round(img.shape[2] * s)), max(w, round(img.shape[3] * s))),
        mode="bilinear",
        align_corners=False,
        antialias=True,
    )
    top, left = (img.shape[2] - h) // 2, (img.shape[3] - w) // 2
    return img[:, :, top : top + h, left : left + w]


# --- rendering one view ----------------------------------------------------------------------------


@dataclass(frozen=True)
class RenderedView:
    """One rendered sample.

    Attributes:
        image: (1, 3, H, W) float RGB 0..255. labels: (1, H, W) int64 :data:`LABELS` values.
        keypoints: (1, 18, 2) OpenPose keypoints in pixels (``invisible.pose.skeleton.JOINTS`` order).
        visible: (1, 18) bool: inside the image and not hidden behind another surface.
        keypoints_3d: (1, 18, 3) metres, world.
        box: (x0, y0, x1, y1) pixel box of the person (skin and clothes); height_px: its height.
        angles: (1, J, 3) the angles rendered (yaw included in the root), degrees.
    """

    image: torch.Tensor
    labels: torch.Tensor
    keypoints: torch.Tensor
    visible: torch.Tensor
    keypoints_3d: torch.Tensor
    box: tuple[float, float, float, float]
    height_px: float
    angles: torch.Tensor


def hair_mesh(model: BodyModel, person: Person, vertices: torch.Tensor):
    """The hair shell of ``person`` (:func:`invisible.bodies.hair`, their ``hair_style``) on posed bodies
    (B, V, 3) metres, as a render mesh in their hair colour (differentiable in ``vertices``)."""
    from ..bodies import hair
    from ..render import Material, Mesh

    shell = hair(model, person.hair_style)
    colour = torch.tensor(person.hair_rgb, dtype=vertices.dtype, device=vertices.device) / 255.0
    return Mesh(
        shell.vertices(vertices, model.faces),
        shell.faces,
        vertex_colors=colour.expand(shell.num_vertices, 3),
        material=Material(specular=(0.1, 0.1, 0.1), shininess=8.0),
    )


def _camera(view: View, config: PeopleDatasetConfig, look_at_z: float, dtype: torch.dtype):
    from ..render import Camera, look_at

    az = math.radians(view.camera_azimuth_deg)
    px, py = view.position_m
    eye = (px + view.distance_m * math.sin(az), py - view.distance_m * math.cos(az), view.camera_height_m)
    cam = look_at(torch.tensor(eye, dtype=dtype), torch.tensor([px, py, look_at_z], dtype=dtype))
    return Camera(cam, fov_deg=config.fov_deg, image_size=config.image_size, near=0.05, far=30.0)


def render_view(
    model: BodyModel,
    person: Person,
    view: View,
    config: PeopleDatasetConfig,
    angles: torch.Tensor | None = None,
    shirt_texture: torch.Tensor | None = None,
    background: torch.Tensor | None = None,
) -> RenderedView:
    """Render one sample; differentiable in ``angles`` and ``shirt_texture``.

    Args:
        angles: optional (1, J, 3) anatomical angles in degrees replacing ``view.angles`` (e.g. a
            tensor that requires grad). The view's yaw is added to the root's twist.
        shirt_texture: optional (3, Ht, Wt) RGB 0..1 over the T-shirt's UV chart; default: the
            person's shirt colour.
        background: optional (1, 3, H, W) RGB 0..255 image replacing the room.
    """
    from ..render import DirectionalLight, Material, Mesh, RenderSettings, render

    dtype = model.dtype
    if angles is None:
        angles = torch.tensor(view.angles, dtype=dtype)[None]
    yaw = torch.zeros_like(angles)
    yaw[:, POSE_JOINTS.index("root"), 2] = view.yaw_deg
    angles = angles + yaw
    body = pose_bodies(model, phenotype_tensor(person, dtype), angles)
    verts = body.vertices
    shift = torch.tensor([view.position_m[0], view.position_m[1], 0.0], dtype=dtype)
    shift[2] = -verts[0, :, 2].detach().min()
    verts = verts + shift  # feet on the floor z = 0 at the drawn position
    shirt, pants = tshirt(model), trousers(model)
    shirt_v = shirt.vertices(verts, model.faces, resolve=config.resolve_folds)
    pants_v = pants.vertices(verts, model.faces, resolve=config.resolve_folds)
    if shirt_texture is None:
        shirt_texture = (torch.tensor(person.shirt_rgb, dtype=dtype) / 255.0)[:, None, None].expand(3, 8, 8)
    skin = Material(specular=(0.25, 0.25, 0.25), shininess=12.0)
    cloth = Material(specular=(0.05, 0.05, 0.05), shininess=4.0)
    pants_rgb = (torch.tensor(person.trousers_rgb, dtype=dtype) / 255.0).expand(pants.num_vertices, 3)
    meshes = [
        Mesh(verts, model.faces, vertex_colors=body_colors(model, person), material=skin),
        Mesh(shirt_v, shirt.faces, uvs=shirt.uv, texture=shirt_texture, material=cloth),
        Mesh(pants_v, pants.faces, vertex_colors=pants_rgb, material=cloth),
        hair_mesh(model, person, verts),
    ]
    height = float((verts[0, :, 2].max() - verts[0, :, 2].min()).detach())
    camera = _camera(view, config, look_at_z=0.5 * height, dtype=dtype)
    if background is None:
        meshes += room_meshes(view.room_seed, view.position_m, dtype)
    light = DirectionalLight(
        direction=view.light_direction,
        ambient=(view.ambient,) * 3,
        diffuse=(view.diffuse,) * 3,
        specular=(0.3, 0.3, 0.3),
    )
    out = render(meshes, camera, light, RenderSettings(), background=background)
    labels = torch.where(out.mesh_id < 0, 0, out.mesh_id + 1)
    labels = torch.where(labels >= len(LABELS), 0, labels)  # room surfaces are background
    kp3 = openpose18_keypoints(model, verts)
    screen = camera.to_screen(kp3)  # (1, 18, 3): x, y, depth
    xy = screen[..., :2]
    h, w = config.image_size
    inside = (
        (xy[..., 0] >= 0) & (xy[..., 0] < w) & (xy[..., 1] >= 0) & (xy[..., 1] < h) & (screen[..., 2] > 0)
    )
    cols = xy[..., 0].detach().long().clamp(0, w - 1)
    rows = xy[..., 1].detach().long().clamp(0, h - 1)
    surface = out.depth[0, rows[0], cols[0]][None]
    # A keypoint lies inside the body: it is visible when the surface in front of it is its own side.
    visible = inside & (screen[..., 2].detach() - surface < 0.2)
    person_px = torch.nonzero(labels[0] > 0)
    if person_px.numel():
        y0, x0 = person_px.min(0).values.tolist()
        y1, x1 = (person_px.max(0).values + 1).tolist()
    else:
        x0 = y0 = x1 = y1 = 0
    return RenderedView(
        out.image,
        labels,
        xy,
        visible,
        kp3,
        (float(x0), float(y0), float(x1), float(y1)),
        float(y1 - y0),
        angles,
    )


# --- the dataset -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class PeopleDatasetReport:
    """What :func:`create_people_dataset` did: folder, counts, seconds."""

    root: Path
    count: int
    rendered: int
    skipped: int
    seconds: float
    seconds_per_image: float
    train: list[int] = field(default_factory=list)
    test: list[int] = field(default_factory=list)


def _save_gray(path: Path, arr: np.ndarray) -> None:
    from PIL import Image

    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    Image.fromarray(arr).save(tmp)
    tmp.replace(path)


def render_people_samples(root: str, config: PeopleDatasetConfig, indices: Sequence[int],
                          backgrounds: tuple[str, ...] = (), progress: tuple[int, int] | None = None
                          ) -> list[float]:
    """Render samples ``indices`` of the dataset at ``root`` (images/, masks/, labels/, meta/; each sample a
    function of ``config`` and its index). A Ray task of :func:`create_people_dataset`'s shards, or called
    in process. ``progress``: (total, already done) for a progress bar. Returns the seconds per sample."""
    from ..runs import atomic_write_text
    from .images import save_image

    root = Path(root)
    model = load_body_model()
    people = sample_people(config.num_people, config.people_seed)
    bar = None
    if progress is not None and indices:
        from tqdm.auto import tqdm

        bar = tqdm(total=progress[0], initial=progress[1], desc="render people", unit="image")
    seconds_each = []
    for i in indices:
        t = time.perf_counter()
        view = draw_view(config, i, backgrounds)
        bg = None
        if view.background != "room":
            bg = _background_image(Path(config.backgrounds) / view.background, config.image_size)
        with torch.no_grad():
            r = render_view(model, people[view.person], view, config, background=bg)
        stem = f"{i:05d}"
        save_image(r.image[0], root / "images" / f"{stem}.png")
        labels = r.labels[0].to(torch.uint8).numpy()
        _save_gray(root / "masks" / f"{stem}.png", ((labels == 2) * 255).astype(np.uint8))
        _save_gray(root / "labels" / f"{stem}.png", labels)
        p = people[view.person]
        meta = {
            **asdict(view),
            "person_name": p.name,
            "phenotype": p.phenotype,
            "age_years": p.age_years,
            "skin_rgb": p.skin_rgb,
            "keypoints_px": [
                [float(x), float(y), bool(v)]
                for (x, y), v in zip(r.keypoints[0].tolist(), r.visible[0].tolist(), strict=True)
            ],
            "keypoints_3d": r.keypoints_3d[0].tolist(),
            "box_px": list(r.box),
            "height_px": r.height_px,
            "image_size": list(config.image_size),
            "tshirt_pixels": int((labels == 2).sum()),
        }
        seconds_each.append(time.perf_counter() - t)
        meta["render_seconds"] = seconds_each[-1]
        atomic_write_text(root / "meta" / f"{stem}.json", json.dumps(meta, indent=1))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return seconds_each


def create_people_dataset(
    out: str | Path,
    count: int,
    config: PeopleDatasetConfig | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    ray: str | None = None,
    shards: int | None = None,
) -> PeopleDatasetReport:
    """Render ``count`` samples into ``out`` (see the module docstring); reruns resume or extend it.

    Args:
        out: the dataset folder. Rerunning with the same config resumes; a larger ``count`` extends it.
        config: the draws and rendering settings (:class:`PeopleDatasetConfig`).
        progress: show a progress bar.
        log: also report the summary line to this callable.
        ray: None renders here; ``"auto"`` or a cluster address renders the missing samples in ``shards``
            Ray tasks (:mod:`invisible.sweeps`). Every sample is a function of the config and
            its index only, so the files are the same either way.
        shards: number of Ray tasks (default: one per CPU of the cluster).
    """
    from ..runs import RunFolder, atomic_write_text
    from .datasets import split_indices
    from .images import list_images

    config = config or PeopleDatasetConfig()
    if int(count) < 1:
        raise PeopleDatasetError(f"count: expected at least one sample, got {count}")
    count = int(count)
    run = RunFolder(
        out,
        {"command": "dataset people", "count": count, **asdict(config), "test_fraction": TEST_FRACTION},
        resume_ignore=("count",),
    )
    root = run.root
    for sub in ("images", "masks", "labels", "meta"):
        (root / sub).mkdir(exist_ok=True)
    t0 = time.perf_counter()
    backgrounds = tuple(p.name for p in list_images(config.backgrounds)) if config.backgrounds else ()
    if config.backgrounds and not backgrounds:
        raise PeopleDatasetError(f"backgrounds: no images in {config.backgrounds}")
    todo = [i for i in range(count) if not (root / "meta" / f"{i:05d}.json").is_file()]
    if not todo:
        seconds_each: list[float] = []
    elif ray is None:
        seconds_each = render_people_samples(str(root), config, todo, backgrounds,
                                             (count, count - len(todo)) if progress else None)
    else:
        from ..sweeps import connect, run_jobs

        k = max(1, min(len(todo), shards or int(connect(ray).cluster_resources().get("CPU", 1))))
        jobs = [{"root": str(root.resolve()), "config": config, "indices": todo[j::k],
                 "backgrounds": backgrounds} for j in range(k)]
        parts = run_jobs(render_people_samples, jobs, ray=ray, names=[f"shard {j + 1}/{k}" for j in range(k)],
                         log=log, purpose="Rendering people on a Ray cluster")
        seconds_each = [t for part in parts for t in part]
    train, test = split_indices(count, TEST_FRACTION, config.seed)
    atomic_write_text(
        root / "split.json",
        json.dumps({"seed": config.seed, "test_fraction": TEST_FRACTION, "train": train, "test": test}),
    )
    seconds = time.perf_counter() - t0
    per = float(np.mean(seconds_each)) if seconds_each else math.nan
    message = f"{len(todo)} rendered, {count - len(todo)} already done, {seconds:.1f} s ({per:.2f} s/image)"
    run.log(message)
    if log:
        log(message)
    return PeopleDatasetReport(root, count, len(todo), count - len(todo), seconds, per, train, test)


class RenderedPeople:
    """A rendered people folder as dict samples.

    ``dataset[i]`` has ``"image"`` (3, H, W) float RGB 0..255, ``"mask"`` (1, H, W) 0/1 (the visible
    T-shirt), ``"labels"`` (H, W) int64, ``"keypoints"`` (18, 3) x, y pixels and visibility (1/0),
    ``"height_px"``, ``"meta"`` (the JSON) and ``"index"``. ``split`` picks ``"train"``, ``"test"`` or
    ``"all"``.
    """

    def __init__(self, root: str | Path, split: str = "all") -> None:
        from .datasets import rendered_split_ids

        self.root = Path(root)
        self.ids = rendered_split_ids(self.root, split, PeopleDatasetError, "people",
                                      "invisible dataset people")

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, i: int) -> dict:
        from PIL import Image

        from .images import load_image

        stem = f"{self.ids[i]:05d}"
        meta = json.loads((self.root / "meta" / f"{stem}.json").read_text())
        labels = torch.from_numpy(
            np.asarray(Image.open(self.root / "labels" / f"{stem}.png")).astype(np.int64)
        )
        kp = torch.tensor([[x, y, float(v)] for x, y, v in meta["keypoints_px"]], dtype=torch.float32)
        return {
            "image": load_image(self.root / "images" / f"{stem}.png"),
            "mask": (labels == 2).float()[None],
            "labels": labels,
            "keypoints": kp,
            "height_px": float(meta["height_px"]),
            "meta": meta,
            "index": self.ids[i],
        }
