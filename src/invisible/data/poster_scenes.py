"""Poster scene datasets: a posed person holding a rectangular poster, rendered with Mitsuba 3.

``create_poster_dataset(out, variant, count)`` writes, per sample ``i`` (``{i:05d}``):
    - ``scenes/{i}.xml``: the Mitsuba 3 scene (version 3.0.0); with ``legacy_xml`` also
      ``scenes_0.6.0/{i}.xml`` in the thesis's Mitsuba 0.6.0 format (camelCase parameters);
    - ``renders/{i}.exr`` (linear RGB, float) and ``renders/{i}.png`` (tone mapped: clamp + sRGB curve);
    - ``masks/{i}.png``: the projected poster filled (white = poster), from the model, view and projection
      matrices (:mod:`invisible.data.poster_geometry`), not from the render;
    - ``meta/{i}.json``: the sample's random draws (person, pose, x, z, rotation, seed), the projected
      corners and the (3, 3) texture-to-image homography for the dataset's texture size (written last: a
      sample is complete when its meta file exists, which is how a rerun resumes);
and once: ``meshes/*.ply`` (each person/pose used, split into skin, shirt and trousers), ``split.json``
(the seeded 9:1 train/test split), ``config.yaml``, ``log.txt``.

Variants (thesis table 4.1; centimetres and degrees, see the geometry module's convention):

==========================  =============  ==============  ====================
variant                     z (distance)   x (sideways)    rotation about y
==========================  =============  ==============  ====================
``all``                     0 to -300      -100 to 100     300 to 60 (-60..60)
``same_distance``           0              -100 to 100     300 to 60
``same_rotation``           0 to -300      -100 to 100     0
``same_distance_rotation``  0              -100 to 100     0
==========================  =============  ==============  ====================

The scene: the thesis's perspective camera (fov 45 on y, film 432 x 368) looking along -z, a constant
environment emitter (radiance 1: the background renders white), diffuse materials, the path tracer.
The thesis's own XML files are not available here; the camera placement (origin (0, 100, 300) cm, looking
horizontally at 1 m height, so the person stands 3 to 6 m away) and the A2 poster are this module's choice,
recorded in every dataset's ``config.yaml``.

Mitsuba 3 (PyPI ``mitsuba``, the ``scalar_rgb`` variant, no system library) is needed only to render; the
dataset reader :class:`PosterScenes` does not import it.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from .._checks import InvisibleError, check_choice, require_extra
from ..runs import RunFolder, atomic_write_bytes, atomic_write_text
from .datasets import split_indices
from .poster_geometry import CameraSettings, PosterSettings, poster_view

VARIANTS: dict[str, dict[str, tuple[float, float]]] = {
    "all": {"z": (-300.0, 0.0), "x": (-100.0, 100.0), "rotation": (-60.0, 60.0)},
    "same_distance": {"z": (0.0, 0.0), "x": (-100.0, 100.0), "rotation": (-60.0, 60.0)},
    "same_rotation": {"z": (-300.0, 0.0), "x": (-100.0, 100.0), "rotation": (0.0, 0.0)},
    "same_distance_rotation": {"z": (0.0, 0.0), "x": (-100.0, 100.0), "rotation": (0.0, 0.0)},
}
"""Sampling ranges of each dataset variant: z and x in centimetres, rotation in degrees (uniform)."""

POSES: tuple[str, ...] = (
    "a_pose",
    "arms_down",
    "raise_left_arm",
    "raise_right_arm",
    "arms_up",
    "hands_up",
    "wave_right",
    "wave_left",
    "walk_25",
    "walk_75",
)
"""The ten standing poses of :mod:`invisible.bodies.poses` the people take (none reaches the poster)."""

MATERIALS = ("skin", "shirt", "trousers")
TEST_FRACTION = 0.1


class PosterDatasetError(InvisibleError, ValueError):
    """A poster dataset folder is missing, incomplete or inconsistent."""


@dataclass(frozen=True)
class SceneSettings:
    """Everything that fixes a poster dataset besides its variant and count (all recorded in config.yaml)."""

    camera: CameraSettings = field(default_factory=CameraSettings)
    poster: PosterSettings = field(default_factory=PosterSettings)
    spp: int = 64
    """Samples per pixel of the path tracer."""
    max_depth: int = 8
    """Path length limit of the path tracer."""
    emitter_radiance: float = 1.0
    """Radiance of the constant environment emitter (linear)."""
    texture_size: tuple[int, int] = (128, 128)
    """(Ht, Wt) of the poster texture the saved homographies map from."""
    people: str = "anny"
    """``anny`` (the ten people of :func:`invisible.bodies.people.ten_people`, drawn with ``seed``) or
    ``stand_in`` (a box figure, for tests; no anny needed)."""
    seed: int = 0
    """Seeds every random draw (sample ``i`` uses its own generator seeded from (seed, i)) and the split."""

    def __post_init__(self) -> None:
        if self.spp < 1 or self.max_depth < 1:
            raise InvisibleError(f"spp and max_depth must be >= 1, got {self.spp}, {self.max_depth}")
        check_choice(self.people, ("anny", "stand_in"), "people source")
        if min(self.texture_size) < 2:
            raise InvisibleError(f"texture_size must be at least 2x2 pixels, got {self.texture_size}")


@dataclass(frozen=True)
class SampleParams:
    """The random draws of one sample: person and pose indices, translation (cm) and rotation (degrees)."""

    index: int
    person: int
    pose: str
    x: float
    z: float
    rotation_deg: float
    seed: int


def draw_sample(variant: str, index: int, seed: int, num_people: int = 10) -> SampleParams:
    """Draw sample ``index`` of ``variant``; independent of the dataset's size (extending keeps samples)."""
    check_choice(variant, tuple(VARIANTS), "poster dataset variant")
    s = int(seed) * 1_000_003 + int(index)
    g = torch.Generator().manual_seed(s)
    u = torch.rand(5, generator=g, dtype=torch.float64).tolist()
    r = VARIANTS[variant]

    def pick(key: str, v: float) -> float:
        lo, hi = r[key]
        return lo + (hi - lo) * v

    return SampleParams(
        index=int(index),
        person=min(int(u[0] * num_people), num_people - 1),
        pose=POSES[min(int(u[1] * len(POSES)), len(POSES) - 1)],
        x=pick("x", u[2]),
        z=pick("z", u[3]),
        rotation_deg=pick("rotation", u[4]),
        seed=s,
    )


# --- people as meshes -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class PersonMesh:
    """A posed person in scene centimetres (y up, facing +z, feet on y = 0, centred on x = z = 0).

    Attributes:
        vertices: (V, 3) float64 cm; faces: (F, 3) int64; material: (F,) int64 index into ``MATERIALS``.
        colours: linear RGB reflectance of each material (skin, shirt, trousers).
    """

    vertices: torch.Tensor
    faces: torch.Tensor
    material: torch.Tensor
    colours: tuple[tuple[float, float, float], ...]

    @property
    def height(self) -> float:
        return float(self.vertices[:, 1].max() - self.vertices[:, 1].min())

    def poster_centre(self, poster: PosterSettings) -> tuple[float, float]:
        """(height, forward offset) in cm of the poster's centre in front of this person's chest."""
        cy = poster.centre_height * self.height
        band = (self.vertices[:, 1] - cy).abs() <= poster.height_cm / 2
        front = float(self.vertices[band, 2].max()) if bool(band.any()) else float(self.vertices[:, 2].max())
        return cy, front + poster.gap_cm


def srgb_to_linear(rgb: Sequence[float]) -> tuple[float, float, float]:
    """sRGB 0..255 -> linear reflectance 0..1 (the sRGB transfer curve)."""
    out = []
    for c in rgb:
        c = c / 255.0
        out.append(c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4)
    return tuple(out)


def _anny_to_scene(vertices_m: torch.Tensor) -> torch.Tensor:
    """anny metres (x, y, z; Z up, facing -Y) -> scene cm (x, z, -y): y up, facing +z; feet on y = 0."""
    v = vertices_m.double() * 100.0
    out = torch.stack([v[:, 0], v[:, 2], -v[:, 1]], dim=1)
    out[:, 1] -= out[:, 1].min()
    return out


def anny_people_meshes(people: Sequence[int], poses: Sequence[str], seed: int = 0) -> list[PersonMesh]:
    """Posed anny people (``people[k]`` of :func:`~invisible.bodies.people.ten_people` in ``poses[k]``).

    Faces under the T-shirt and trousers garments get the person's shirt and trousers colours.
    """
    from ..bodies.garment import trousers, tshirt
    from ..bodies.model import load_body_model
    from ..bodies.people import phenotype_tensor, ten_people
    from ..bodies.poses import library_poses
    from ..bodies.posing import pose_bodies

    model = load_body_model()
    everyone = ten_people(seed)
    chosen = [everyone[p] for p in people]
    angles, trans = library_poses(list(poses))
    with torch.no_grad():
        bodies = pose_bodies(model, phenotype_tensor(chosen), angles, trans)
    material = torch.zeros(model.faces.shape[0], dtype=torch.int64)
    material[trousers(model).body_face.cpu()] = 2
    material[tshirt(model).body_face.cpu()] = 1
    out = []
    for k, person in enumerate(chosen):
        colours = tuple(srgb_to_linear(c) for c in (person.skin_rgb, person.shirt_rgb, person.trousers_rgb))
        out.append(PersonMesh(_anny_to_scene(bodies.vertices[k].cpu()), model.faces.cpu(), material, colours))
    return out


def _box(lo: Sequence[float], hi: Sequence[float]) -> tuple[torch.Tensor, torch.Tensor]:
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = torch.tensor([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)], dtype=torch.float64)
    f = torch.tensor(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ],
        dtype=torch.int64,
    )
    return v, f


def stand_in_mesh(person: int = 0, pose: str = "a_pose") -> PersonMesh:
    """A box figure 175 cm tall (head, torso, arms, legs), for tests and development without anny.

    ``person`` shifts the colours and ``pose`` is ignored (it always stands with its arms down).
    """
    parts = [
        ((-20, 95, -12), (20, 150, 12), 1),
        ((-10, 150, -10), (10, 175, 10), 0),
        ((-30, 90, -6), (-21, 150, 6), 1),
        ((21, 90, -6), (30, 150, 6), 1),
        ((-18, 0, -8), (-2, 95, 8), 2),
        ((2, 0, -8), (18, 95, 8), 2),
    ]
    vs, fs, ms, n = [], [], [], 0
    for lo, hi, mat in parts:
        v, f = _box(lo, hi)
        vs.append(v)
        fs.append(f + n)
        ms.append(torch.full((f.shape[0],), mat, dtype=torch.int64))
        n += v.shape[0]
    tone = 0.1 * (person % 5)
    colours = ((0.6 - tone, 0.45 - tone / 2, 0.35 - tone / 2), (0.1, 0.2, 0.6), (0.05, 0.05, 0.08))
    return PersonMesh(torch.cat(vs), torch.cat(fs), torch.cat(ms), colours)


def write_ply(path: str | Path, vertices: torch.Tensor, faces: torch.Tensor) -> Path:
    """Write a binary little-endian PLY triangle mesh (float32 vertices, int32 indices), atomically."""
    v = vertices.detach().cpu().numpy().astype("<f4")
    f = faces.detach().cpu().numpy().astype("<i4")
    header = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    rows = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rows["n"], rows["i"] = 3, f
    return atomic_write_bytes(path, header + v.tobytes() + rows.tobytes())


def write_person_meshes(folder: str | Path, name: str, mesh: PersonMesh) -> dict[str, str]:
    """Write one PLY per material that has faces; returns {material: file name} (relative to ``folder``)."""
    files = {}
    for k, mat in enumerate(MATERIALS):
        sel = mesh.material == k
        if not bool(sel.any()):
            continue
        faces = mesh.faces[sel]
        used, inverse = torch.unique(faces, return_inverse=True)
        fname = f"{name}_{mat}.ply"
        write_ply(Path(folder) / fname, mesh.vertices[used], inverse.reshape(-1, 3))
        files[mat] = fname
    return files


# --- scene XML --------------------------------------------------------------------------------------------


def _fmt(v: float) -> str:
    return f"{float(v):.6g}"


def _vec(v: Sequence[float]) -> str:
    return ", ".join(_fmt(c) for c in v)


def scene_xml(
    params: SampleParams,
    settings: SceneSettings,
    meshes: dict[str, str],
    colours: dict[str, tuple[float, float, float]],
    poster_centre: tuple[float, float],
    mesh_dir: str = "../meshes",
    version: str = "3.0.0",
    include_person: bool = True,
    poster_emitter: bool = False,
) -> str:
    """The Mitsuba scene of one sample as XML text.

    Args:
        meshes: {material: PLY file name} of the person; colours: {material: linear RGB}.
        poster_centre: (height, forward offset) cm of the poster in the person's frame.
        mesh_dir: the meshes' folder relative to the XML file.
        version: ``"3.0.0"`` (Mitsuba 3, snake_case parameters) or ``"0.6.0"`` (the thesis's Mitsuba 0.6
            format: camelCase parameters; radiances stay ``rgb``, which both versions read as white, where a
            0.6 ``spectrum`` value would turn non-white in Mitsuba 3's RGB mode).
        include_person: False renders the poster alone (tests of the mask).
        poster_emitter: make the poster an area light of radiance 1 and drop the environment (tests of
            the mask: the poster's pixels are then exactly its coverage).
    """
    check_choice(version, ("3.0.0", "0.6.0"), "scene XML version")
    old = version == "0.6.0"
    cam, poster = settings.camera, settings.poster
    name = lambda snake, camel: camel if old else snake  # noqa: E731
    group = (
        f'<rotate y="1" angle="{_fmt(params.rotation_deg)}"/>'
        f'<translate x="{_fmt(params.x)}" y="0" z="{_fmt(params.z)}"/>'
    )
    lines = [
        f'<scene version="{version}">',
        f'  <integrator type="path"><integer name="{name("max_depth", "maxDepth")}" '
        f'value="{settings.max_depth}"/></integrator>',
        '  <sensor type="perspective">',
        f'    <string name="{name("fov_axis", "fovAxis")}" value="y"/>',
        f'    <float name="fov" value="{_fmt(cam.fov_y_deg)}"/>',
        f'    <float name="{name("near_clip", "nearClip")}" value="{_fmt(cam.near)}"/>',
        f'    <float name="{name("far_clip", "farClip")}" value="{_fmt(cam.far)}"/>',
        f'    <transform name="{name("to_world", "toWorld")}"><lookat origin="{_vec(cam.origin)}" '
        f'target="{_vec(cam.target)}" up="{_vec(cam.up)}"/></transform>',
        f'    <sampler type="independent"><integer name="{name("sample_count", "sampleCount")}" '
        f'value="{settings.spp}"/><integer name="seed" value="{params.seed % 2**31}"/></sampler>',
        f'    <film type="hdrfilm"><integer name="width" value="{cam.width}"/>'
        f'<integer name="height" value="{cam.height}"/></film>',
        "  </sensor>",
    ]
    if not poster_emitter:
        lines.append(
            f'  <emitter type="constant"><rgb name="radiance" '
            f'value="{_fmt(settings.emitter_radiance)}"/></emitter>'
        )
    if include_person:
        for mat, fname in meshes.items():
            lines += [
                f'  <shape type="ply" id="person_{mat}">',
                f'    <string name="filename" value="{mesh_dir}/{fname}"/>',
                f'    <transform name="{name("to_world", "toWorld")}">{group}</transform>',
                f'    <bsdf type="diffuse"><rgb name="reflectance" value="{_vec(colours[mat])}"/></bsdf>',
                "  </shape>",
            ]
    lines += [
        '  <shape type="rectangle" id="poster">',
        f'    <transform name="{name("to_world", "toWorld")}">'
        f'<scale x="{_fmt(poster.width_cm / 2)}" y="{_fmt(poster.height_cm / 2)}" z="1"/>'
        f'<translate x="0" y="{_fmt(poster_centre[0])}" z="{_fmt(poster_centre[1])}"/>{group}</transform>',
    ]
    if poster_emitter:
        lines.append('    <emitter type="area"><rgb name="radiance" value="1"/></emitter>')
    else:
        lines.append(
            f'    <bsdf type="diffuse"><rgb name="reflectance" value="{_vec(poster.reflectance)}"/></bsdf>'
        )
    lines += ["  </shape>", "</scene>", ""]
    return "\n".join(lines)


# --- rendering --------------------------------------------------------------------------------------------


def _mitsuba():
    mi = require_extra("mitsuba", "scenes", "Rendering poster scenes")
    if mi.variant() is None:
        mi.set_variant("scalar_rgb")
    return mi


def render_scene(xml_path: str | Path, spp: int | None = None, seed: int = 0) -> np.ndarray:
    """Render a Mitsuba scene file; returns the (H, W, 3) float32 linear RGB image."""
    mi = _mitsuba()
    scene = mi.load_file(str(xml_path))
    img = mi.render(scene, spp=spp or 0, seed=seed % 2**31)
    return np.asarray(img, dtype=np.float32)[..., :3]


def tone_map(linear: np.ndarray) -> np.ndarray:
    """Linear RGB (H, W, 3) -> uint8 sRGB (clamp to 0..1, the sRGB transfer curve)."""
    c = np.clip(linear, 0.0, 1.0)
    s = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
    return np.clip(np.round(s * 255.0), 0, 255).astype(np.uint8)


def _write_with_suffix(path: Path, write: Callable[[Path], None]) -> None:
    """Write through ``write(tmp)`` to a temporary name with the same suffix, then rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    write(tmp)
    tmp.replace(path)


def save_exr(path: str | Path, linear: np.ndarray) -> None:
    mi = _mitsuba()
    bmp = mi.Bitmap(np.ascontiguousarray(linear, dtype=np.float32), mi.Bitmap.PixelFormat.RGB)
    _write_with_suffix(Path(path), lambda p: bmp.write(str(p)))


def save_png(path: str | Path, rgb8: np.ndarray) -> None:
    from PIL import Image

    _write_with_suffix(Path(path), lambda p: Image.fromarray(rgb8).save(p))


def _render_job(job: tuple[str, str, str, str, int, int]) -> tuple[str, float]:
    """Worker: render one sample (XML -> EXR + PNG). Returns (stem, seconds)."""
    xml, exr, png, stem, spp, seed = job
    t = time.perf_counter()
    img = render_scene(xml, spp, seed)
    save_exr(exr, img)
    save_png(png, tone_map(img))
    return stem, time.perf_counter() - t


# --- dataset creation --------------------------------------------------------------------------------------


def _settings_dict(settings: SceneSettings) -> dict:
    return asdict(settings)


def _meshes_for(
    samples: Sequence[SampleParams], settings: SceneSettings, mesh_dir: Path
) -> dict[tuple[int, str], tuple[dict[str, str], dict, tuple[float, float]]]:
    """Write the PLY meshes of every (person, pose) the samples use; returns their files, colours, poster
    centre. Meshes already on disk are reused (their poster centre is cached in ``meshes/index.json``)."""
    index_path = mesh_dir / "index.json"
    index = json.loads(index_path.read_text()) if index_path.is_file() else {}
    need = sorted({(s.person, s.pose) for s in samples} - {tuple(json.loads(k)) for k in index})
    if need:
        if settings.people == "anny":
            meshes = anny_people_meshes([p for p, _ in need], [q for _, q in need], settings.seed)
        else:
            meshes = [stand_in_mesh(p, q) for p, q in need]
        for (p, q), mesh in zip(need, meshes, strict=True):
            files = write_person_meshes(mesh_dir, f"person{p:02d}_{q}", mesh)
            index[json.dumps([p, q])] = {
                "files": files,
                "colours": dict(zip(MATERIALS, mesh.colours, strict=True)),
                "poster_centre": list(mesh.poster_centre(settings.poster)),
                "height_cm": mesh.height,
            }
        atomic_write_text(index_path, json.dumps(index, indent=1))
    out = {}
    for s in samples:
        e = index[json.dumps([s.person, s.pose])]
        out[(s.person, s.pose)] = (
            e["files"],
            {k: tuple(v) for k, v in e["colours"].items()},
            tuple(e["poster_centre"]),
        )
    return out


@dataclass(frozen=True)
class DatasetReport:
    """What :func:`create_poster_dataset` did: samples rendered now, skipped (done before), seconds."""

    root: Path
    count: int
    rendered: int
    skipped: int
    seconds: float
    seconds_per_render: float
    train: list[int]
    test: list[int]


def create_poster_dataset(
    out: str | Path,
    variant: str = "all",
    count: int = 2000,
    settings: SceneSettings | None = None,
    processes: int = 1,
    legacy_xml: bool = False,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> DatasetReport:
    """Generate (or resume, or extend) a poster scene dataset; see the module docstring for the layout.

    Args:
        out: the dataset folder. Rerunning with the same settings resumes; a larger ``count`` extends it
            (sample ``i`` never depends on ``count``).
        variant: one of :data:`VARIANTS`.
        processes: render in this many worker processes (each runs Mitsuba on its own).
        legacy_xml: also write each scene in the Mitsuba 0.6.0 format (``scenes_0.6.0/``).
    """
    settings = settings or SceneSettings()
    check_choice(variant, tuple(VARIANTS), "poster dataset variant")
    if count < 1:
        raise InvisibleError(f"count must be >= 1, got {count}")
    if processes < 1:
        raise InvisibleError(f"processes must be >= 1, got {processes}")
    config = {
        "command": "dataset poster",
        "variant": variant,
        "ranges": VARIANTS[variant],
        "settings": _settings_dict(settings),
        "poses": list(POSES),
        "count": count,
        "legacy_xml": legacy_xml,
        "test_fraction": TEST_FRACTION,
    }
    run = RunFolder(out, config, resume_ignore=("count", "legacy_xml"))
    root = run.root
    for sub in ("scenes", "renders", "masks", "meta", "meshes"):
        (root / sub).mkdir(exist_ok=True)
    t0 = time.perf_counter()
    samples = [draw_sample(variant, i, settings.seed) for i in range(count)]
    todo = [s for s in samples if not (root / "meta" / f"{s.index:05d}.json").is_file()]
    meshes = _meshes_for(todo, settings, root / "meshes")
    jobs, metas = [], {}
    for s in todo:
        stem = f"{s.index:05d}"
        files, colours, centre = meshes[(s.person, s.pose)]
        xml = scene_xml(s, settings, files, colours, centre)
        atomic_write_text(root / "scenes" / f"{stem}.xml", xml)
        if legacy_xml:
            atomic_write_text(
                root / "scenes_0.6.0" / f"{stem}.xml",
                scene_xml(s, settings, files, colours, centre, version="0.6.0"),
            )
        view = poster_view(settings.camera, settings.poster, s.x, s.z, s.rotation_deg, centre)
        mask = view.mask(settings.camera)
        save_png(root / "masks" / f"{stem}.png", (mask.numpy() * 255).astype(np.uint8))
        metas[stem] = {
            **asdict(s),
            "variant": variant,
            "poster_centre_cm": list(centre),
            "corners_px": view.corners.tolist(),
            "texture_size": list(settings.texture_size),
            "homography": view.homography(settings.texture_size).tolist(),
            "mask_pixels": int(mask.sum()),
        }
        jobs.append(
            (
                str(root / "scenes" / f"{stem}.xml"),
                str(root / "renders" / f"{stem}.exr"),
                str(root / "renders" / f"{stem}.png"),
                stem,
                settings.spp,
                s.seed,
            )
        )
    seconds_each = []

    def finish(stem: str, sec: float) -> None:
        seconds_each.append(sec)
        metas[stem]["render_seconds"] = sec
        atomic_write_text(root / "meta" / f"{stem}.json", json.dumps(metas[stem], indent=1))

    bar = None
    if progress and jobs:
        from tqdm.auto import tqdm

        bar = tqdm(total=count, initial=count - len(jobs), desc=f"render {variant}", unit="scene")
    if processes == 1 or len(jobs) <= 1:
        for job in jobs:
            finish(*_render_job(job))
            if bar is not None:
                bar.update(1)
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(min(processes, len(jobs))) as pool:
            for stem, sec in pool.imap_unordered(_render_job, jobs):
                finish(stem, sec)
                if bar is not None:
                    bar.update(1)
    if bar is not None:
        bar.close()
    train, test = split_indices(count, TEST_FRACTION, settings.seed)
    atomic_write_text(
        root / "split.json",
        json.dumps({"seed": settings.seed, "test_fraction": TEST_FRACTION, "train": train, "test": test}),
    )
    seconds = time.perf_counter() - t0
    per = float(np.mean(seconds_each)) if seconds_each else math.nan
    message = f"{len(jobs)} rendered, {count - len(jobs)} already done, {seconds:.1f} s ({per:.2f} s/render)"
    run.log(message)
    if log:
        log(message)
    return DatasetReport(root, count, len(jobs), count - len(jobs), seconds, per, train, test)


# --- reading ---------------------------------------------------------------------------------------------


class PosterScenes:
    """A poster dataset folder as dict samples for the attack loop.

    ``dataset[i]`` has ``"image"`` (3, H, W) float RGB 0..255 (the tone-mapped render), ``"mask"``
    (1, H, W) 0/1 (the projected poster), ``"homography"`` (3, 3) float32 (texture pixels -> image pixels,
    corner-origin convention) and ``"index"``. ``split`` picks ``"train"``, ``"test"`` or ``"all"``.
    Images and masks are loaded once and kept in memory as 8-bit (a 432 x 368 sample is about 0.6 MB, so
    a 2000-scene dataset takes about 1.2 GB); a sample is converted to float when it is read.
    """

    def __init__(self, root: str | Path, split: str = "all") -> None:
        from .datasets import rendered_split_ids
        from .images import load_image

        self.root = Path(root)
        self.ids = rendered_split_ids(self.root, split, PosterDatasetError, "poster",
                                      "invisible dataset poster")
        self.meta = [json.loads((self.root / "meta" / f"{i:05d}.json").read_text()) for i in self.ids]
        # PNG renders are 8-bit, so uint8 storage is exact
        self.images = [load_image(self.root / "renders" / f"{i:05d}.png", dtype=torch.uint8)
                       for i in self.ids]
        self.masks = [load_image(self.root / "masks" / f"{i:05d}.png", dtype=torch.uint8)[:1] > 127
                      for i in self.ids]
        sizes = {tuple(m["texture_size"]) for m in self.meta}
        if len(sizes) > 1:
            raise PosterDatasetError(f"{self.root}: samples disagree on the texture size ({sorted(sizes)})")
        self.texture_size = tuple(sizes.pop()) if sizes else (128, 128)
        self.variant = self.meta[0]["variant"] if self.meta else None

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, i: int) -> dict:
        ht, wt = self.texture_size
        return {
            "image": self.images[i].float(),
            "mask": self.masks[i].float(),
            "index": int(i),
            "sample": self.ids[i],
            "homography": torch.tensor(self.meta[i]["homography"], dtype=torch.float32),
            "texture_h": int(ht),
            "texture_w": int(wt),
        }


class PosterCrops:
    """Fixed-size windows of a poster dataset around each sample's poster (a training speed-up).

    The network is fully convolutional, so training on a (h, w) window around the poster costs
    ``h * w / (H * W)`` of a full image; the image, the mask and the homography are cropped consistently
    (``H' = T(-x0, -y0) @ H``), so the formation is unchanged. Evaluate on full images.

    Args:
        dataset: samples with ``"image"``, ``"mask"``, ``"homography"`` (e.g. :class:`PosterScenes`).
        size: (h, w) of the window in pixels; it is centred on the poster's centre and kept inside the image.
    """

    def __init__(self, dataset, size: tuple[int, int] = (256, 192)) -> None:
        self.dataset, self.size = dataset, (int(size[0]), int(size[1]))
        if min(self.size) < 16:
            raise PosterDatasetError(f"crop size must be at least 16x16 pixels, got {size}")

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int) -> dict:
        from .poster_geometry import apply_homography

        s = dict(self.dataset[i])
        _, h, w = s["image"].shape
        ch, cw = min(self.size[0], h), min(self.size[1], w)
        hom = s["homography"].double()
        tex_centre = torch.tensor([[s["texture_w"] / 2, s["texture_h"] / 2]], dtype=hom.dtype)
        centre = apply_homography(hom, tex_centre)[0]
        x0 = int(min(max(round(float(centre[0]) - cw / 2), 0), w - cw))
        y0 = int(min(max(round(float(centre[1]) - ch / 2), 0), h - ch))
        shift = torch.eye(3, dtype=hom.dtype)
        shift[0, 2], shift[1, 2] = -x0, -y0
        s["image"] = s["image"][:, y0 : y0 + ch, x0 : x0 + cw]
        s["mask"] = s["mask"][:, y0 : y0 + ch, x0 : x0 + cw]
        s["homography"] = (shift @ hom).to(s["homography"].dtype)
        s["offset"] = (x0, y0)
        return s


__all__ = [
    "MATERIALS",
    "POSES",
    "VARIANTS",
    "DatasetReport",
    "PersonMesh",
    "PosterCrops",
    "PosterDatasetError",
    "PosterScenes",
    "SampleParams",
    "SceneSettings",
    "anny_people_meshes",
    "create_poster_dataset",
    "draw_sample",
    "render_scene",
    "save_exr",
    "save_png",
    "scene_xml",
    "srgb_to_linear",
    "stand_in_mesh",
    "tone_map",
    "write_person_meshes",
    "write_ply",
]
