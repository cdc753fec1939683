"""Dressed people with precomputed rasterisation: the training set of the T-shirt (garment texture) attack.

A garment texture changes only the colour of the garment's pixels, never the geometry. So each sample is
rendered once, here, into per-pixel *layers* (a G-buffer), and an optimiser step only samples the texture,
shades and composites (:class:`invisible.attacks.tshirt.GarmentTexture`), which costs a ``grid_sample``
instead of a render.

The layers come from the renderer itself, using that its output is linear in the garment textures for a
fixed geometry: one render call with a batch of garment textures (all zeros, then the ramp ``(u, v, 1)``
on one garment k at a time) over a black background gives

    - ``base`` = the image with black garments (skin, hair, specular highlights of the garments, and the
      antialiased silhouette), premultiplied by the person's coverage;
    - ``shade_k`` = the blue channel difference of render k = the Phong factor ``ambient + diffuse * cos`` of
      garment k at each pixel (times its coverage at antialiased edges);
    - ``uv_k`` = red and green differences / ``shade_k``: the texture coordinate the renderer sampled;

so that for any textures T_k and background B, exactly as :func:`invisible.render.render` would draw it,

    image = base + 255 * sum_k shade_k * T_k(uv_k) + (1 - alpha) * B      (0..255).

(At antialiased pixels between two garment pixels the recovered uv is the coverage-weighted mean of both,
a sub-pixel difference.) ``tests/data/test_dressed.py`` checks the formula against the renderer.

Samples and split: people from :func:`invisible.bodies.sample_people`, poses from a pool of the static library
poses plus seeded random plausible poses (walking and running phases are left out: the motions are kept
unseen for the transfer evaluation). ``test_people`` people and a ``test_fraction`` of the pose pool are held
out; every ``1 / test_fraction``-th sample is a test sample drawn from the held-out people *and* poses,
the others from the training people and poses, so a test sample's person and pose never occur in training.
Backgrounds are procedural rooms (:func:`invisible.data.people.room_meshes`) rendered without a person, in two
disjoint banks (train and test).

Motion datasets (``DressedConfig.motion``, a :class:`DressedMotion`): the pose pool is instead the frames of a
gait (running or walking, looping over its cycle) after ``warmup`` frames, and the held-out poses are the
frames of a contiguous block of cycle phases, so no test frame's body pose occurs in training. The T-shirt's
geometry then comes from a *garment source*: ``"skinned"`` (the garment skinned to the body, as for library
poses) or ``"simulated"`` (cloth simulated with Newton on each person playing the gait,
:func:`invisible.bodies.cloth.simulate_motion`, cached per frame in ``checkpoints/cloth/person_XX/`` and
resumable; the checks per person in ``cloth.json``, the T-shirt's vertices per pool frame in
``garments/person_XX.npz``). Both keep the garment's topology and UVs, and the layers are rendered the same
way from whatever vertices the source gives (``garment_vertices`` of :func:`render_layers`), so a loader,
attack or evaluation never needs to know how the geometry was made. Two datasets that differ only in the
source draw the same samples (people, frames, cameras, lights, backgrounds).

Folder layout (``create_dressed_dataset``): ``config.yaml``, ``log.txt``, ``backgrounds.npz`` (train and test
banks, (K, 3, H, W) uint8), ``samples/{i:05d}.npz`` (the layers), ``meta/{i:05d}.json`` (draws, keypoints,
``garment_geometry``; written last, so a rerun resumes), ``split.json``; simulated-garment datasets also
``cloth.json``, ``garments/`` and ``checkpoints/cloth/``.

Convention:
    World: metres, anny's frame (Z up, the person faces -Y); the pelvis near the origin. Cameras orbit the
    person's centre (:func:`invisible.render.orbit_camera`: azimuth 0 in front, degrees). The light is a
    directional light from the camera. Images (3, H, W) float RGB 0..255; textures RGB 0..1; UVs in the
    OBJ convention (v up), as :class:`invisible.render.Mesh`.
"""

from __future__ import annotations

import io
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from .._checks import InvisibleError, check_choice

GARMENT_NAMES: tuple[str, ...] = ("tshirt", "trousers")
"""The textured garments, in layer order: ``garment`` value k + 1 marks garment k's pixels."""
GARMENT_SOURCES: tuple[str, ...] = ("skinned", "simulated")
"""Where a motion dataset's T-shirt geometry comes from (:class:`DressedMotion`)."""
RAMP_SIZE = 1024


class DressedDatasetError(InvisibleError, ValueError):
    """A dressed-people dataset setting or folder cannot be used; the message says why."""


@dataclass(frozen=True)
class DressedMotion:
    """A gait's frames as the pose pool, and the source of the T-shirt's geometry (module docstring)."""

    gait: str = "run"
    """``run`` or ``walk`` (or ``running``, ``walking``), :data:`invisible.bodies.GAITS`."""
    frames: int = 30
    """Frames in the pose pool (frame ``warmup`` on), looping over the cycle."""
    cycle_frames: int = 30
    """Frames per gait cycle (the cycle's duration is the gait's; this sets the frame rate)."""
    warmup: int = 5
    """Frames played before the pool starts, so a simulated garment has left its skinned start."""
    garment: str = "skinned"
    """The T-shirt's geometry: ``skinned`` to the body or ``simulated`` as cloth."""
    substeps: int = 10
    """Cloth solver steps per frame (:class:`invisible.bodies.cloth.ClothSettings`; simulated only)."""
    iterations: int = 10
    """VBD iterations per solver step (simulated only)."""

    def __post_init__(self) -> None:
        from ..bodies import BodyInputError, gait_name

        try:
            object.__setattr__(self, "gait", gait_name(self.gait))
        except BodyInputError as exc:
            raise DressedDatasetError(f"motion.gait: {exc}") from None
        check_choice(self.garment, GARMENT_SOURCES, "motion.garment (garment source)")
        if int(self.frames) < 2 or int(self.cycle_frames) < 2 or int(self.warmup) < 0:
            raise DressedDatasetError(
                f"motion: expected frames >= 2, cycle_frames >= 2 and warmup >= 0, got {self.frames}, "
                f"{self.cycle_frames}, {self.warmup}"
            )
        if int(self.substeps) < 1 or int(self.iterations) < 1:
            raise DressedDatasetError(
                f"motion: expected substeps and iterations >= 1, got {self.substeps}, {self.iterations}"
            )


@dataclass
class DressedConfig:
    """The draws and rendering settings of a dressed-people dataset (ranges are uniform)."""

    image_size: tuple[int, int] = (512, 512)
    """(H, W) of the renders in pixels; the network sees them at this size."""
    seed: int = 0
    """Seed of every draw; sample i uses ``torch.Generator().manual_seed(seed * 1000003 + i)``."""
    people_seed: int = 0
    """Seed of the people (:func:`invisible.bodies.sample_people`)."""
    num_people: int = 10
    """Distinct people."""
    test_people: int = 2
    """People held out for the test split (the last ones: one man and one woman)."""
    random_poses: int = 120
    """Seeded random plausible poses in the pose pool (plus the static library poses)."""
    test_fraction: float = 0.1
    """Share of test samples, and of the pose pool held out."""
    azimuth_deg: tuple[float, float] = (-30.0, 30.0)
    """Camera azimuth around the person (0 = in front), degrees."""
    elevation_deg: tuple[float, float] = (-10.0, 20.0)
    """Camera elevation above the person's centre, degrees."""
    distance_m: tuple[float, float] = (3.0, 4.5)
    """Camera distance from the person's centre, metres."""
    fov_deg: float = 45.0
    """Vertical field of view, degrees."""
    shift: float = 0.08
    """Largest offset of the look-at point from the person's centre, as a fraction of the distance."""
    ambient: tuple[float, float] = (0.45, 0.65)
    """Ambient light intensity."""
    diffuse: tuple[float, float] = (0.3, 0.5)
    """Intensity of the directional light from the camera."""
    backgrounds: int = 48
    """Rendered rooms per bank (train and test banks each)."""
    resolve_folds: bool = False
    """Push garment vertices caught in skin folds out of the body (slower, see ``Garment.vertices``)."""
    motion: DressedMotion | None = None
    """Poses from a gait's frames and the T-shirt's geometry source (None: library and random poses,
    skinned garments)."""

    def __post_init__(self) -> None:
        if isinstance(self.motion, Mapping):  # read back from config.yaml
            unknown = set(self.motion) - set(DressedMotion.__dataclass_fields__)
            if unknown:
                raise DressedDatasetError(f"motion: unknown settings {sorted(unknown)}")
            self.motion = DressedMotion(**self.motion)
        if self.motion is not None and not isinstance(self.motion, DressedMotion):
            raise DressedDatasetError(f"motion: expected a DressedMotion or None, got {self.motion!r}")
        h, w = (int(v) for v in self.image_size)
        if h < 64 or w < 64:
            raise DressedDatasetError(
                f"image_size: expected (H, W) of at least 64 pixels, got {self.image_size}"
            )
        self.image_size = (h, w)
        if not 0 < self.test_fraction < 0.5:
            raise DressedDatasetError(
                f"test_fraction: expected a value in (0, 0.5), got {self.test_fraction}"
            )
        if not 1 <= self.test_people < self.num_people:
            raise DressedDatasetError(
                f"test_people: expected 1..{self.num_people - 1}, got {self.test_people}"
            )
        if self.random_poses < 0 or self.backgrounds < 1:
            raise DressedDatasetError(
                f"random_poses >= 0 and backgrounds >= 1 expected, got "
                f"{self.random_poses}, {self.backgrounds}"
            )
        for name in ("azimuth_deg", "elevation_deg", "distance_m", "ambient", "diffuse"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise DressedDatasetError(f"{name}: expected (low, high) with low <= high, got {(lo, hi)}")
        if self.distance_m[0] <= 0.8:
            raise DressedDatasetError(
                f"distance_m: the camera must stay more than 0.8 m away, got {self.distance_m}"
            )


# --- layers ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GarmentLayers:
    """Per-pixel layers of B renders (see the module docstring), all (B, C, H, W) float32.

    Attributes:
        base: (B, 3, H, W) 0..255, the person with black garments over black (premultiplied).
        alpha: (B, 1, H, W) 0..1 coverage of the person (antialiased).
        shade: (B, G, H, W) Phong factor of garment k's contribution to each pixel (times its coverage;
            0 where garment k is not seen), G = len(:data:`GARMENT_NAMES`).
        uv: (B, 2G, H, W) texture coordinates (u_k, v_k) of garment k, channels 2k and 2k + 1 (OBJ
            convention; 0 where garment k is not seen).
        keypoints: (B, 18, 3) ground-truth OpenPose keypoints: x, y pixels and visibility 1/0.
    """

    base: torch.Tensor
    alpha: torch.Tensor
    shade: torch.Tensor
    uv: torch.Tensor
    keypoints: torch.Tensor


def _ramp(dtype: torch.dtype) -> torch.Tensor:
    """(3, R, R) texture whose bilinear sample at uv is (u, v, 1) (texel centres; v up, row 0 at v = 1)."""
    t = (torch.arange(RAMP_SIZE, dtype=dtype) + 0.5) / RAMP_SIZE
    u = t.view(1, -1).expand(RAMP_SIZE, RAMP_SIZE)
    v = t.flip(0).view(-1, 1).expand(RAMP_SIZE, RAMP_SIZE)
    return torch.stack([u, v, torch.ones_like(u)])


def check_garment_vertices(model, garment_vertices: Mapping[str, torch.Tensor] | None, batch: int) -> dict:
    """Validate garment vertex overrides ``{garment name: (B, G, 3) metres}`` against the garments' topology.

    Returns:
        the overrides as a dict (empty for None).
    Raises:
        DressedDatasetError: for a garment not in :data:`GARMENT_NAMES` or a shape other than (B, G, 3).
    """
    from ..bodies import make_garment

    out = dict(garment_vertices or {})
    for name, v in out.items():
        if name not in GARMENT_NAMES:
            raise DressedDatasetError(
                f"garment_vertices: unknown garment {name!r}; expected one of {', '.join(GARMENT_NAMES)}"
            )
        g = make_garment(model, name).num_vertices
        if v.dim() != 3 or tuple(v.shape) != (batch, g, 3):
            raise DressedDatasetError(
                f"garment_vertices[{name!r}]: expected ({batch}, {g}, 3) metres over the {name}'s own "
                f"vertices (same topology), got {tuple(v.shape)}"
            )
    return out


def dressed_meshes(
    model,
    person,
    vertices: torch.Tensor,
    textures: Sequence[torch.Tensor],
    resolve_folds: bool = False,
    garment_vertices: Mapping[str, torch.Tensor] | None = None,
) -> list:
    """Render meshes of posed bodies (B, V, 3) metres: [body, T-shirt, trousers, hair], the garments textured.

    Args:
        textures: one texture per :data:`GARMENT_NAMES` garment, (3, Ht, Wt) or (B, 3, Ht, Wt) RGB 0..1.
        garment_vertices: optional ``{garment name: (B, G, 3) metres}`` replacing that garment's skinned
            vertices, e.g. a simulated T-shirt (:mod:`invisible.bodies.cloth`); faces and UVs stay the
            garment's own.
    """
    from ..bodies import body_colors, trousers, tshirt
    from ..render import Material, Mesh
    from .people import hair_mesh

    override = check_garment_vertices(model, garment_vertices, vertices.shape[0])
    skin = Material(specular=(0.25, 0.25, 0.25), shininess=12.0)
    cloth = Material(specular=(0.05, 0.05, 0.05), shininess=4.0)
    meshes = [Mesh(vertices, model.faces, vertex_colors=body_colors(model, person), material=skin)]
    for garment, tex in zip((tshirt(model), trousers(model)), textures, strict=True):
        if garment.name in override:
            gv = override[garment.name].to(vertices)
        else:
            gv = garment.vertices(vertices, model.faces, resolve=resolve_folds)
        meshes.append(Mesh(gv, garment.faces, uvs=garment.uv, texture=tex, material=cloth))
    meshes.append(hair_mesh(model, person, vertices))
    return meshes


def camera_light(
    centre: torch.Tensor,
    azimuth_deg: float,
    elevation_deg: float,
    distance_m: float,
    config: DressedConfig,
    ambient: float,
    diffuse: float,
    look_offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
):
    """The camera orbiting ``centre`` (3,) metres and a directional light from that camera."""
    from ..render import DirectionalLight, orbit_camera

    target = centre.double() + torch.tensor(look_offset, dtype=torch.float64)
    camera = orbit_camera(
        azimuth_deg,
        elevation_deg,
        distance_m,
        config.image_size,
        config.fov_deg,
        target=target.float(),
        near=0.05,
        far=50.0,
    )
    eye = camera.eye()[0].double()
    direction = (eye - target) / (eye - target).norm()
    light = DirectionalLight(
        direction=tuple(float(x) for x in direction),
        ambient=(ambient,) * 3,
        diffuse=(diffuse,) * 3,
        specular=(0.3, 0.3, 0.3),
    )
    return camera, light


def render_layers(
    model,
    person,
    vertices: torch.Tensor,
    camera,
    light,
    resolve_folds: bool = False,
    garment_vertices: Mapping[str, torch.Tensor] | None = None,
) -> GarmentLayers:
    """Render the layers of one posed person (1, V, 3) metres with ``camera`` (batch 1) and ``light``.

    One render call with the garment textures batched: all zeros, then the ramp on each garment in turn
    (see the module docstring), so each garment's contribution is separate even where antialiasing blends
    it into a neighbouring pixel of another surface. ``garment_vertices``: ``{name: (1, G, 3)}`` overrides
    of the garments' geometry (see :func:`dressed_meshes`).
    """
    from ..bodies import openpose18_keypoints
    from ..render import RenderSettings, render

    dtype = vertices.dtype
    ramp = _ramp(dtype)
    zero = torch.zeros_like(ramp)
    g = len(GARMENT_NAMES)
    textures = [torch.stack([zero] + [ramp if j == k else zero for j in range(g)]) for k in range(g)]
    meshes = dressed_meshes(model, person, vertices, textures, resolve_folds, garment_vertices)
    with torch.no_grad():
        out = render(meshes, camera, light, RenderSettings(background_color=(0.0, 0.0, 0.0)))
    img = out.image / 255.0  # (1 + G, 3, H, W)
    diff = img[1:] - img[:1]  # (G, 3, H, W): shade * (u, v, 1) of garment k
    shade = diff[:, 2].clamp_min(0)  # (G, H, W)
    on = shade > 1e-4
    uv = torch.where(on[:, None], diff[:, :2] / shade.clamp_min(1e-4)[:, None], torch.zeros_like(diff[:, :2]))
    shade = torch.where(on, shade, torch.zeros_like(shade))
    kp3 = openpose18_keypoints(model, vertices)
    screen = camera.to_screen(kp3.to(camera.cam_from_world.dtype))  # (1, 18, 3)
    h, w = camera.image_size
    xy = screen[..., :2]
    inside = (
        (xy[..., 0] >= 0) & (xy[..., 0] < w) & (xy[..., 1] >= 0) & (xy[..., 1] < h) & (screen[..., 2] > 0)
    )
    cols, rows = xy[..., 0].long().clamp(0, w - 1), xy[..., 1].long().clamp(0, h - 1)
    surface = out.depth[0, rows[0], cols[0]][None]
    visible = inside & (screen[..., 2] - surface < 0.2)  # a keypoint lies inside the body
    keypoints = torch.cat([xy, visible[..., None].to(xy.dtype)], -1)
    return GarmentLayers(
        base=(img[:1] * 255.0).float(),
        alpha=out.alpha[:1].float(),
        shade=shade[None].float(),
        uv=uv.clamp(0, 1).reshape(1, 2 * g, h, w).float(),
        keypoints=keypoints.float(),
    )


def person_centre(vertices: torch.Tensor) -> torch.Tensor:
    """(3,) centre of the bounding box of one body's vertices (1, V, 3), metres."""
    v = vertices[0].detach()
    return (v.amin(0) + v.amax(0)) / 2


def plain_textures(person, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(2, 3) the person's own plain garment colours (T-shirt, trousers), RGB 0..1."""
    return torch.tensor([person.shirt_rgb, person.trousers_rgb], dtype=dtype) / 255.0


# --- draws -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DressedView:
    """The draws of one sample: person, pose (pool index), camera, light and background.

    Attributes:
        index, seed: sample index and the seed it was drawn with; split: ``"train"`` or ``"test"``.
        person: index into the people; pose: index into :func:`pose_pool`; pose_name: its name.
        azimuth_deg, elevation_deg, distance_m: camera placement around the person's centre.
        look_offset_m: (x, y, z) offset of the look-at point from the centre, metres.
        ambient, diffuse: light intensities; background: index into the split's background bank.
    """

    index: int
    seed: int
    split: str
    person: int
    pose: int
    pose_name: str
    azimuth_deg: float
    elevation_deg: float
    distance_m: float
    look_offset_m: tuple[float, float, float]
    ambient: float
    diffuse: float
    background: int


def motion_frames(motion: DressedMotion):
    """The :class:`invisible.bodies.Motion` a motion dataset plays: ``warmup + frames`` frames of the gait
    (float64; what a garment source simulates), of which the pool is frame ``warmup`` on."""
    from ..bodies import gait_frames

    return gait_frames(motion.gait, motion.warmup + motion.frames, motion.cycle_frames, dtype=torch.float64)


def pose_pool(config: DressedConfig) -> tuple[tuple[str, ...], torch.Tensor]:
    """The pose pool: names and (P, J, 3) degrees: static library poses, then ``random_poses`` random ones;
    for a motion dataset the gait's frames instead (``run_005``: frame 5 of the motion)."""
    from ..bodies import POSE_LIBRARY, library_poses, random_poses

    if config.motion is not None:
        m = config.motion
        names = tuple(f"{m.gait}_{t:03d}" for t in range(m.warmup, m.warmup + m.frames))
        return names, motion_frames(m).angles[m.warmup :]
    names = tuple(POSE_LIBRARY)
    angles = library_poses(names, dtype=torch.float64)[0]
    if config.random_poses:
        g = torch.Generator().manual_seed(int(config.seed) * 7919 + 17)
        rand = random_poses(config.random_poses, g, dtype=torch.float64)
        angles = torch.cat([angles, rand])
        names = names + tuple(f"random_{k:03d}" for k in range(config.random_poses))
    return names, angles


def pool_translation(config: DressedConfig) -> torch.Tensor | None:
    """(P, 3) root translation of each pool pose, metres (a motion's vertical bob); None for library poses."""
    if config.motion is None:
        return None
    return motion_frames(config.motion).translation[config.motion.warmup :]


def _held_out_frames(motion: DressedMotion, test_fraction: float) -> list[int]:
    """Pool indices of a motion's held-out frames: every frame whose cycle phase is one of the last
    ``round(test_fraction * n)`` phases the pool's first cycle (n = min(frames, cycle_frames)) plays."""
    first = min(motion.frames, motion.cycle_frames)
    n_test = max(1, round(test_fraction * first))
    held = {(motion.warmup + k) % motion.cycle_frames for k in range(first - n_test, first)}
    return [k for k in range(motion.frames) if (motion.warmup + k) % motion.cycle_frames in held]


def split_pools(config: DressedConfig) -> dict[str, dict[str, list[int]]]:
    """``{"train": {"people": [...], "poses": [...]}, "test": {...}}``: disjoint people and pose indices
    (a random share of the pose pool held out; for a motion, a contiguous block of cycle phases)."""
    names, _ = pose_pool(config)
    if config.motion is not None:
        test_poses = _held_out_frames(config.motion, config.test_fraction)
    else:
        order = torch.randperm(
            len(names), generator=torch.Generator().manual_seed(int(config.seed) + 101)
        ).tolist()
        test_poses = order[: max(1, round(config.test_fraction * len(names)))]
    train_poses = sorted(set(range(len(names))) - set(test_poses))
    people = list(range(config.num_people))
    return {
        "train": {"people": people[: -config.test_people], "poses": train_poses},
        "test": {"people": people[-config.test_people :], "poses": sorted(test_poses)},
    }


def sample_split(config: DressedConfig, index: int) -> str:
    """``"test"`` for every k-th sample (k = round(1 / test_fraction); index k - 1, 2k - 1, ...), else
    ``"train"``."""
    k = max(2, round(1 / config.test_fraction))
    return "test" if index % k == k - 1 else "train"


def _uniform(g: torch.Generator, lo: float, hi: float) -> float:
    return float(lo + (hi - lo) * torch.rand((), generator=g, dtype=torch.float64))


def draw_dressed_view(config: DressedConfig, index: int) -> DressedView:
    """The draws of sample ``index`` (deterministic in ``config.seed`` and ``index`` only)."""
    seed = int(config.seed) * 1000003 + int(index)
    g = torch.Generator().manual_seed(seed)
    split = sample_split(config, index)
    pools = split_pools(config)[split]
    names, _ = pose_pool(config)
    person = pools["people"][int(torch.randint(len(pools["people"]), (), generator=g))]
    pose = pools["poses"][int(torch.randint(len(pools["poses"]), (), generator=g))]
    az, el = _uniform(g, *config.azimuth_deg), _uniform(g, *config.elevation_deg)
    dist = _uniform(g, *config.distance_m)
    s = config.shift * dist
    offset = (_uniform(g, -s, s), 0.0, _uniform(g, -s, s))
    return DressedView(
        int(index),
        seed,
        split,
        int(person),
        int(pose),
        names[pose],
        az,
        el,
        dist,
        offset,
        _uniform(g, *config.ambient),
        _uniform(g, *config.diffuse),
        int(torch.randint(config.backgrounds, (), generator=g)),
    )


# --- backgrounds -----------------------------------------------------------------------------------


def render_backgrounds(config: DressedConfig, count: int, seed: int) -> torch.Tensor:
    """(count, 3, H, W) uint8 empty procedural rooms (:func:`invisible.data.people.room_meshes`) seen from
    cameras like the samples' (seeded)."""
    from ..render import DirectionalLight, RenderSettings, orbit_camera, render
    from .people import room_meshes

    out = []
    for k in range(count):
        g = torch.Generator().manual_seed(int(seed) * 1000003 + k)
        room = room_meshes(int(torch.randint(2**31 - 1, (), generator=g)))
        az, el = _uniform(g, -35.0, 35.0), _uniform(g, -10.0, 20.0)
        cam = orbit_camera(
            az,
            el,
            _uniform(g, *config.distance_m),
            config.image_size,
            config.fov_deg,
            target=(0.0, 0.0, _uniform(g, 0.7, 1.2)),
            near=0.05,
            far=50.0,
        )
        light = DirectionalLight(
            direction=(0.3, -1.0, 0.8),
            ambient=(_uniform(g, 0.5, 0.8),) * 3,
            diffuse=(0.3, 0.3, 0.3),
            specular=(0.0, 0.0, 0.0),
        )
        with torch.no_grad():
            img = render(room, cam, light, RenderSettings(background_color=(128.0, 128.0, 128.0))).image
        out.append(img[0].clamp(0, 255).round().to(torch.uint8))
    return torch.stack(out)


# --- the dataset folder ----------------------------------------------------------------------------


def _npz_bytes(**arrays: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def layers_to_arrays(layers: GarmentLayers, i: int = 0) -> dict[str, np.ndarray]:
    """Compact arrays of render ``i`` of ``layers`` for ``samples/*.npz`` (uint8 / float16)."""
    return {
        "base": layers.base[i].clamp(0, 255).round().to(torch.uint8).numpy(),
        "alpha": (layers.alpha[i] * 255).round().to(torch.uint8).numpy(),
        "shade": layers.shade[i].to(torch.float16).numpy(),
        "uv": layers.uv[i].to(torch.float16).numpy(),
    }


def arrays_to_sample(arrays) -> dict[str, torch.Tensor]:
    """Inverse of :func:`layers_to_arrays`: float32 tensors ``base``, ``alpha``, ``shade``, ``uv``."""
    return {
        "base": torch.from_numpy(arrays["base"].astype(np.float32)),
        "alpha": torch.from_numpy(arrays["alpha"].astype(np.float32) / 255.0),
        "shade": torch.from_numpy(arrays["shade"].astype(np.float32)),
        "uv": torch.from_numpy(arrays["uv"].astype(np.float32)),
    }


def pose_vertices(
    model, person, angles: torch.Tensor, translation: torch.Tensor | None = None
) -> torch.Tensor:
    """(B, V, 3) posed vertices of ``person`` for (B, J, 3) angles in degrees (no grad)."""
    from ..bodies import phenotype_tensor, pose_bodies

    with torch.no_grad():
        return pose_bodies(
            model,
            phenotype_tensor(person, model.dtype),
            angles.to(model.dtype),
            None if translation is None else translation.to(model.dtype),
        ).vertices


def sample_scene(model, config: DressedConfig, index: int, people=None, angles: torch.Tensor | None = None):
    """Everything sample ``index`` renders: ``(view, person, vertices (1, V, 3) metres, camera, light)``.

    Args:
        people, angles: the config's people and pose-pool angles when already at hand (else built here).
    """
    from ..bodies import sample_people

    people = people if people is not None else sample_people(config.num_people, config.people_seed)
    angles = angles if angles is not None else pose_pool(config)[1]
    view = draw_dressed_view(config, index)
    person = people[view.person]
    shift = pool_translation(config)
    shift = None if shift is None else shift[view.pose][None]
    verts = pose_vertices(model, person, angles[view.pose][None], shift)
    camera, light = camera_light(person_centre(verts), view.azimuth_deg, view.elevation_deg, view.distance_m,
                                 config, view.ambient, view.diffuse, view.look_offset_m)
    return view, person, verts, camera, light


def create_dressed_dataset(
    out: str | Path,
    count: int,
    config: DressedConfig | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> Path:
    """Render ``count`` samples' layers into ``out`` (see the module docstring); a rerun resumes or extends.

    Returns:
        the folder.
    """
    from ..bodies import load_body_model, sample_people
    from ..runs import RunFolder, atomic_write_bytes, atomic_write_text
    from .dressed_cloth import garment_source

    config = config or DressedConfig()
    if int(count) < 2:
        raise DressedDatasetError(f"count: expected at least 2 samples (train and test), got {count}")
    count = int(count)
    run = RunFolder(
        out, {"command": "dataset dressed", "count": count, **asdict(config)}, resume_ignore=("count",)
    )
    root = run.root
    for sub in ("samples", "meta"):
        (root / sub).mkdir(exist_ok=True)
    t0 = time.perf_counter()
    if not (root / "backgrounds.npz").is_file():
        banks = {
            split: render_backgrounds(config, config.backgrounds, config.seed * 2 + k).numpy()
            for k, split in enumerate(("train", "test"))
        }
        atomic_write_bytes(root / "backgrounds.npz", _npz_bytes(**banks))
        run.log(f"rendered {2 * config.backgrounds} backgrounds in {time.perf_counter() - t0:.1f} s")
    todo = [i for i in range(count) if not (root / "meta" / f"{i:05d}.json").is_file()]
    model = load_body_model()
    people = sample_people(config.num_people, config.people_seed)
    _, angles = pose_pool(config)
    persons = {draw_dressed_view(config, i).person for i in todo}
    def note(line: str) -> None:
        run.log(line)
        if log:
            log(line)

    source = garment_source(model, config, people, persons, root, progress, note) if todo else None
    geometry = "skinned" if config.motion is None else config.motion.garment
    bar = None
    if progress and todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=count, initial=count - len(todo), desc="render dressed people", unit="sample")
    seconds = []
    for i in todo:
        t = time.perf_counter()
        view, person, verts, camera, light = sample_scene(model, config, i, people, angles)
        layers = render_layers(model, person, verts, camera, light, config.resolve_folds, source(view))
        stem = f"{i:05d}"
        atomic_write_bytes(root / "samples" / f"{stem}.npz", _npz_bytes(**layers_to_arrays(layers)))
        seconds.append(time.perf_counter() - t)
        meta = {
            **asdict(view),
            "person_name": person.name,
            "plain_rgb": [list(person.shirt_rgb), list(person.trousers_rgb)],
            "keypoints_px": layers.keypoints[0].tolist(),
            "garment_pixels": [float(layers.shade[0, k].gt(0).sum()) for k in range(len(GARMENT_NAMES))],
            "person_pixels": float(layers.alpha.sum()),
            "render_seconds": seconds[-1],
            "garment_geometry": geometry,
        }
        atomic_write_text(root / "meta" / f"{stem}.json", json.dumps(meta))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    split = {s: [i for i in range(count) if sample_split(config, i) == s] for s in ("train", "test")}
    atomic_write_text(
        root / "split.json",
        json.dumps({**split_pools(config), **{f"{k}_samples": v for k, v in split.items()}}),
    )
    per = float(np.mean(seconds)) if seconds else math.nan
    run.log(f"{len(todo)} rendered, {count - len(todo)} already done ({per:.2f} s/sample)")
    if log:
        log(f"{len(todo)} samples rendered ({per:.2f} s each), {count - len(todo)} already there")
    return root


def load_config(root: str | Path) -> DressedConfig:
    """The :class:`DressedConfig` a dataset folder was made with."""
    import yaml

    path = Path(root) / "config.yaml"
    if not path.is_file():
        raise DressedDatasetError(f"{root}: not a dressed-people dataset (no config.yaml)")
    doc = yaml.safe_load(path.read_text())
    fields = {
        k: tuple(v) if isinstance(v, list) else v
        for k, v in doc.items()
        if k in DressedConfig.__dataclass_fields__
    }
    return DressedConfig(**fields)


class DressedPeople:
    """A dressed-people folder as dict samples for :class:`invisible.attacks.tshirt.GarmentTexture`.

    ``dataset[i]``: ``base`` (3, H, W) 0..255, ``alpha`` (1, H, W), ``shade`` (G, H, W), ``uv`` (2G, H, W),
    ``background`` (3, H, W) 0..255 (the sample's own, from its split's bank), ``plain`` (2, 3) RGB 0..1 (the
    person's garment colours), ``joints`` (1, 18, 3) ground truth (x, y, visibility), ``index`` (position
    here) and ``sample`` (the file index).

    Args:
        split: ``"train"``, ``"test"`` or ``"all"``.
        limit: use at most the first ``limit`` samples of the split.
    """

    def __init__(self, root: str | Path, split: str = "train", limit: int | None = None) -> None:
        check_choice(split, ("train", "test", "all"), "split")
        self.root = Path(root)
        path = self.root / "split.json"
        if not path.is_file():
            raise DressedDatasetError(
                f"{self.root}: not a finished dressed-people dataset (no split.json); "
                "create it with invisible.data.dressed.create_dressed_dataset"
            )
        doc = json.loads(path.read_text())
        ids = (
            sorted(doc["train_samples"] + doc["test_samples"]) if split == "all" else doc[f"{split}_samples"]
        )
        self.ids = list(ids if limit is None else ids[: int(limit)])
        self.split = split
        self.config = load_config(self.root)
        with np.load(self.root / "backgrounds.npz") as banks:
            self.banks = {k: torch.from_numpy(banks[k]) for k in ("train", "test")}

    def __len__(self) -> int:
        return len(self.ids)

    def meta(self, i: int) -> dict:
        return json.loads((self.root / "meta" / f"{self.ids[i]:05d}.json").read_text())

    def garment_vertices(self, i: int) -> dict[str, torch.Tensor] | None:
        """The garment vertex overrides sample ``i`` was rendered with (``{"tshirt": (1, G, 3)}`` metres for a
        simulated T-shirt), or None where its garments are skinned to the body (see :func:`render_layers`)."""
        meta = self.meta(i)
        if meta.get("garment_geometry", "skinned") == "skinned":
            return None
        from .dressed_cloth import load_garment_frames

        return {"tshirt": load_garment_frames(self.root, meta["person"])[meta["pose"]][None]}

    def __getitem__(self, i: int) -> dict:
        stem = f"{self.ids[i]:05d}"
        meta = self.meta(i)
        with np.load(self.root / "samples" / f"{stem}.npz") as arrays:
            sample = arrays_to_sample(arrays)
        sample["background"] = self.banks[meta["split"]][meta["background"]].float()
        sample["plain"] = torch.tensor(meta["plain_rgb"], dtype=torch.float32) / 255.0
        sample["joints"] = np.asarray(meta["keypoints_px"], dtype=np.float64)[None]
        sample["index"] = int(i)
        sample["sample"] = int(self.ids[i])
        return sample


__all__ = [
    "GARMENT_NAMES",
    "GARMENT_SOURCES",
    "DressedConfig",
    "DressedDatasetError",
    "DressedMotion",
    "DressedPeople",
    "DressedView",
    "GarmentLayers",
    "arrays_to_sample",
    "camera_light",
    "check_garment_vertices",
    "create_dressed_dataset",
    "draw_dressed_view",
    "dressed_meshes",
    "layers_to_arrays",
    "load_config",
    "motion_frames",
    "person_centre",
    "plain_textures",
    "pool_translation",
    "pose_pool",
    "pose_vertices",
    "render_backgrounds",
    "render_layers",
    "sample_scene",
    "sample_split",
    "split_pools",
]
