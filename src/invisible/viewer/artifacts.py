"""The artifact convention the viewer reads, validated loaders for it, and writers producers can call.

Convention (every file is optional; the viewer shows what is there and lists what it had to skip)::

    RUN/
      config.yaml                 shown as text
      metrics.json                scalars (nested keys joined with '.') shown as a table
      figures/**/*.png|jpg        2D panels (input, heat maps, attributions, detections), sorted by path
      artifacts/
        mesh.npz                  a mesh; more meshes as mesh_<name>.npz (e.g. mesh_garment.npz)
          vertices  (V, 3) or (T, V, 3) float, metres, anny's frame (Z up, the person faces -Y);
                    T > 1 is a sequence driven by the frame slider
          faces     (F, 3) int, 0-based vertex indices
          saliency  (V,) or (T, V) float, optional: per-vertex importance, colour-mapped
          saliency_<what>  more named fields, same shapes (e.g. saliency_mean_grad, saliency_mean_mag)
          vertex_colors    (V, 3) optional: float RGB 0..1 or uint8 0..255
          uv        (V, 2) optional: one texture coordinate per vertex, OBJ convention (u right, v up,
                    (0, 0) the bottom-left of the image), as invisible.render.Mesh and bodies.Garment;
                    or (T, 2) with uv_faces (F, 3) indices per face corner (split at the seams on load)
        texture.png               texture of mesh.npz (needs uv); texture_<name>.png for mesh_<name>.npz;
                                  a texture with no mesh is shown as a 2D panel
        cameras.json              a camera rig (radial analysis), see CameraRig / write_cameras:
          {"target": [x, y, z], "up": [0, 0, 1], "fov_deg": 40, "aspect": 1.0, "metric": "joint_ratio",
           "views": [{"name": "az030_el10", "azimuth_deg": 30, "elevation_deg": 10, "distance": 3.0,
                      "metrics": {"joint_ratio": 0.8}, "image": "figures/views/az030_el10.png"}, ...]}
          a view gives "position" [x, y, z] metres or azimuth/elevation (degrees, as
          invisible.render.camera.orbit_eye: azimuth 0 in front on -Y, counter-clockwise from above)
          and distance (metres) around "target"; "image" is relative to RUN/
        frames/*.png              a 2D sequence (zero-padded names, sorted), driven by the frame slider;
        frames/<sequence>/*.png   several named sequences

Writers (:func:`write_mesh`, :func:`write_cameras`, :func:`write_frame`) produce exactly this layout with
atomic writes, so producers never spell the file names themselves.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from PIL import Image

from .._checks import ShapeError
from ._arrays import check_array, texture_to_uint8, to_numpy, vertex_colors_to_uint8
from ._errors import ArtifactError, NotARunFolderError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
RUN_MARKERS = ("config.yaml", "metrics.json", "figures", "artifacts")


@dataclass(frozen=True)
class MeshArtifact:
    """One validated mesh, ready to show.

    Attributes:
        name: "mesh" for ``mesh.npz``, else the ``<name>`` of ``mesh_<name>.npz``.
        vertices: (T, V, 3) float32 positions, metres (T = 1 for a static mesh).
        faces: (F, 3) int64 vertex indices.
        saliency: field name -> (T, V) or (1, V) float64 per-vertex values.
        vertex_colors: (V, 3) uint8 or None.
        uv: (V, 2) float32 OBJ-convention texture coordinates or None.
        texture: (Ht, Wt, 3|4) uint8 or None (only with ``uv``).
        source_index: (V,) int64, the input vertex each vertex came from when ``uv_faces`` split the
            input at UV seams (see :func:`make_mesh`), else None.
        n_source: the number of input vertices (equal to V unless split).
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    saliency: dict[str, np.ndarray] = field(default_factory=dict)
    vertex_colors: np.ndarray | None = None
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    source_index: np.ndarray | None = None
    n_source: int | None = None

    def split(self, values: Any, axis: int) -> Any:
        """Per-input-vertex ``values`` (vertex axis ``axis``) on this mesh's vertices: taken through
        ``source_index`` when the mesh was split at UV seams and ``values`` has ``n_source`` entries there;
        else returned unchanged. Mappings (saliency fields) are split value by value."""
        if isinstance(values, Mapping):
            return {k: self.split(v, axis) for k, v in values.items()}
        if values is None or self.source_index is None:
            return values
        a = to_numpy(values, self.name)
        return np.take(a, self.source_index, axis=axis) if a.shape[axis] == self.n_source else values

    @property
    def n_frames(self) -> int:
        """The longest time axis among the vertices and saliency fields."""
        return max([self.vertices.shape[0], *(s.shape[0] for s in self.saliency.values())])


def _indices(x: Any, name: str, bound: int, what: str) -> np.ndarray:
    """(F, 3) integer indices in 0..bound-1 as int64; :class:`ShapeError` naming ``what`` they index."""
    a = to_numpy(x, name)
    check_array(a, ("F", 3), name)
    if not np.issubdtype(a.dtype, np.integer):
        raise ShapeError(f"{name}: expected integer indices, got {a.dtype}")
    if a.size and (a.min() < 0 or a.max() >= bound):
        raise ShapeError(f"{name}: indices must lie in 0..{bound - 1} ({what}), got {a.min()}..{a.max()}")
    return a.astype(np.int64)


def make_mesh(name: str, vertices: Any, faces: Any, *, saliency: Any = None, vertex_colors: Any = None,
              uv: Any = None, uv_faces: Any = None, texture: Any = None) -> MeshArtifact:
    """Validate and normalise a mesh (tensors or arrays; shapes and units as :class:`MeshArtifact`).

    Args:
        vertices: (V, 3) or (T, V, 3) metres.
        faces: (F, 3) integer indices into the V vertices.
        saliency: (V,) or (T, V) values, or a mapping name -> such arrays.
        vertex_colors: (V, 3) float 0..1 or uint8 0..255.
        uv: (V, 2) OBJ-convention coordinates (needed by ``texture``), or (T, 2) with ``uv_faces``.
        uv_faces: optional (F, 3) indices into ``uv`` per face corner (as :class:`invisible.render.Mesh`
            and OBJ files); the mesh is then split at UV seams into one vertex per distinct
            (vertex, uv) corner, and per-vertex values follow (see :meth:`MeshArtifact.split`).
        texture: (3, Ht, Wt) float 0..1 or (Ht, Wt, 3|4) uint8.

    Raises:
        ShapeError: a shape, dtype, index or value does not fit; the message names the field.
    """
    v = to_numpy(vertices, f"{name}.vertices").astype(np.float32)
    if v.ndim == 2:
        v = v[None]
    check_array(v, ("T", "V", 3), f"{name}.vertices")
    n = v.shape[1]
    f = _indices(faces, f"{name}.faces", n, f"the mesh has {n} vertices")
    fields = saliency if isinstance(saliency, Mapping) else {} if saliency is None else {"saliency": saliency}
    sal: dict[str, np.ndarray] = {}
    for key, values in fields.items():
        s = to_numpy(values, f"{name}.{key}").astype(np.float64)
        if s.ndim == 1:
            s = s[None]
        check_array(s, ("T", n), f"{name}.{key}")
        if s.shape[0] not in (1, v.shape[0]) and v.shape[0] != 1:
            raise ShapeError(f"{name}.{key}: {s.shape[0]} frames but the vertices have {v.shape[0]}")
        sal[str(key)] = s
    colors = None
    if vertex_colors is not None:
        colors = vertex_colors_to_uint8(vertex_colors, n, f"{name}.vertex_colors")
    uv_a = None
    if uv is not None:
        uv_a = to_numpy(uv, f"{name}.uv").astype(np.float32)
        check_array(uv_a, ("T", 2) if uv_faces is not None else (n, 2), f"{name}.uv")
    tex = None
    if texture is not None:
        if uv_a is None:
            raise ShapeError(f"{name}.texture: a texture needs uv (V, 2), or (T, 2) with uv_faces")
        tex = texture_to_uint8(texture, f"{name}.texture")
    mesh = MeshArtifact(name, v, f, sal, colors, uv_a, tex, n_source=n)
    if uv_faces is None:
        return mesh
    if uv_a is None:
        raise ShapeError(f"{name}.uv_faces: given without uv")
    uvf = _indices(uv_faces, f"{name}.uv_faces", len(uv_a), f"there are {len(uv_a)} uv")
    if uvf.shape != f.shape:
        raise ShapeError(f"{name}.uv_faces: expected one row per face {f.shape}, got {uvf.shape}")
    corners, inverse = np.unique(np.stack([f.reshape(-1), uvf.reshape(-1)], 1), axis=0, return_inverse=True)
    split = dataclasses.replace(mesh, source_index=corners[:, 0], uv=uv_a[corners[:, 1]],
                                faces=inverse.reshape(-1, 3).astype(np.int64))
    return dataclasses.replace(split, vertices=split.split(v, 1), saliency=split.split(sal, 1),
                               vertex_colors=split.split(colors, 0))


@dataclass(frozen=True)
class CameraView:
    """One view of a rig: its centre (3,) in metres, its metrics, and an optional (H, W, 3|4) uint8 image."""

    name: str
    position: np.ndarray
    metrics: dict[str, float] = field(default_factory=dict)
    image: np.ndarray | None = None


@dataclass(frozen=True)
class CameraRig:
    """Look-at cameras around ``target`` (3,) metres, world ``up`` (3,), vertical ``fov_deg`` degrees,
    ``aspect`` width / height; ``metric`` names the per-view metric that colours the frustums."""

    views: tuple[CameraView, ...]
    target: np.ndarray
    up: np.ndarray
    fov_deg: float = 40.0
    aspect: float = 1.0
    metric: str | None = None


def _vector3(value: Any, key: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ShapeError(f"{key}: expected three numbers [x, y, z], got {value!r}") from None
    if a.shape != (3,) or not np.isfinite(a).all():
        raise ShapeError(f"{key}: expected three finite numbers [x, y, z], got {value!r}")
    return a


def _number(value: Any, key: str) -> float:
    """A finite real number (Python, NumPy scalar or one-element tensor) as a float; bools are refused."""
    if isinstance(value, np.generic) or (isinstance(value, np.ndarray | torch.Tensor) and value.ndim == 0):
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ShapeError(f"{key}: expected a finite number, got {value!r}")
    return float(value)


def make_rig(spec: Mapping[str, Any], root: Path | None = None) -> CameraRig:
    """Validate a rig in the ``cameras.json`` layout (see the module docstring) into a :class:`CameraRig`.

    ``root`` resolves each view's relative ``image`` path; a view's image may also be an array already.
    """
    if not isinstance(spec, Mapping):
        raise ShapeError(f"cameras: expected a mapping with 'views', got {type(spec).__name__}")
    target = _vector3(spec.get("target", (0.0, 0.0, 0.0)), "cameras.target")
    up = _vector3(spec.get("up", (0.0, 0.0, 1.0)), "cameras.up")
    fov = _number(spec.get("fov_deg", 40.0), "cameras.fov_deg")
    aspect = _number(spec.get("aspect", 1.0), "cameras.aspect")
    if not 0 < fov < 180 or aspect <= 0:
        raise ShapeError(f"cameras: fov_deg must lie in (0, 180) and aspect be > 0, got {fov}, {aspect}")
    raw = spec.get("views")
    if not isinstance(raw, Sequence) or isinstance(raw, str) or not raw:
        raise ShapeError("cameras.views: expected a non-empty list of views")
    views = []
    for i, view in enumerate(raw):
        key = f"cameras.views[{i}]"
        if not isinstance(view, Mapping):
            raise ShapeError(f"{key}: expected a mapping, got {type(view).__name__}")
        if "position" in view:
            position = _vector3(view["position"], f"{key}.position")
        else:
            missing = [k for k in ("azimuth_deg", "elevation_deg", "distance") if k not in view]
            if missing:
                raise ShapeError(f"{key}: give 'position' or azimuth_deg, elevation_deg, distance "
                                 f"(missing {', '.join(missing)})")
            from ..render.camera import orbit_eye

            angles = [_number(view[k], f"{key}.{k}") for k in ("azimuth_deg", "elevation_deg", "distance")]
            position = orbit_eye(*angles, target=tuple(target)).double().numpy()[0]
        metrics = {str(k): _number(v, f"{key}.metrics.{k}") for k, v in dict(view.get("metrics", {})).items()}
        image = view.get("image")
        if isinstance(image, str):
            image = read_image((root or Path(".")) / image)
        elif image is not None:
            from ._arrays import image_to_uint8

            image = image_to_uint8(image, f"{key}.image")
        views.append(CameraView(str(view.get("name", f"view{i:03d}")), position, metrics, image))
    metric = spec.get("metric")
    names = sorted({k for v in views for k in v.metrics})
    if metric is not None and metric not in names:
        raise ShapeError(f"cameras.metric: {metric!r} is not a per-view metric; the views have "
                         f"{', '.join(names) or 'no metrics'}")
    return CameraRig(tuple(views), target, up, fov, aspect, metric or (names[0] if names else None))


def read_image(path: Path) -> np.ndarray:
    """A PNG/JPEG as (H, W, 3|4) uint8; :class:`ArtifactError` if it is missing or unreadable."""
    try:
        with Image.open(path) as im:
            im = im.convert("RGBA" if "A" in im.getbands() else "RGB")
            return np.asarray(im, dtype=np.uint8)
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"{path}: cannot read the image ({exc})") from None


@dataclass(frozen=True)
class RunContents:
    """What a run folder holds, as the viewer shows it.

    Attributes:
        root: the run folder.
        config: the parsed ``config.yaml`` ({} if missing).
        metrics: scalar metrics, nested keys joined with '.'.
        meshes: the valid meshes.
        cameras: the camera rig or None.
        panels: (name, path) of each 2D image (figures, textures without a mesh); read on demand.
        sequences: sequence name -> frame paths in order.
        problems: one line per file that exists but was skipped, saying why.
    """

    root: Path
    config: dict[str, Any]
    metrics: dict[str, Any]
    meshes: tuple[MeshArtifact, ...]
    cameras: CameraRig | None
    panels: tuple[tuple[str, Path], ...]
    sequences: dict[str, tuple[Path, ...]]
    problems: tuple[str, ...]

    @property
    def n_frames(self) -> int:
        """Frames of the longest sequence (meshes and 2D sequences); 1 without any."""
        return max([1, *(m.n_frames for m in self.meshes), *(len(s) for s in self.sequences.values())])


def flatten_metrics(obj: Any, prefix: str = "", limit: int = 200) -> dict[str, Any]:
    """Scalars of a nested metrics mapping, keys joined with '.'; lists are skipped (per-item rows)."""
    out: dict[str, Any] = {}
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            if len(out) >= limit:
                break
            if isinstance(v, Mapping):
                out.update(flatten_metrics(v, f"{prefix}{k}.", limit - len(out)))
            elif v is None or isinstance(v, bool | int | float | str):
                out[f"{prefix}{k}"] = v
    return out


def check_run_dir(root: str | Path) -> Path:
    """``root`` as a Path if it is a run folder, else :class:`NotARunFolderError` saying why."""
    path = Path(root)
    if not path.exists():
        raise NotARunFolderError(f"{path}: no such folder")
    if not path.is_dir():
        raise NotARunFolderError(f"{path}: is a file, not a run folder")
    if not any((path / m).exists() for m in RUN_MARKERS):
        raise NotARunFolderError(f"{path}: not a run folder (it has none of {', '.join(RUN_MARKERS)})")
    return path


def _images_in(folder: Path, recursive: bool) -> list[Path]:
    if not folder.is_dir():
        return []
    found = folder.rglob("*") if recursive else folder.glob("*")
    return sorted(p for p in found if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
                  and not p.name.startswith("."))


def load_run(root: str | Path, strict: bool = False) -> RunContents:
    """Read a run folder following the module's convention.

    Args:
        root: the run folder.
        strict: raise on the first malformed file instead of skipping it and recording a problem.

    Raises:
        NotARunFolderError: ``root`` is not a run folder.
        ArtifactError: with ``strict``, a file exists but breaks the convention.
    """
    root = check_run_dir(root)
    problems: list[str] = []

    def skip(path: Path, exc: Exception) -> None:
        if strict:
            raise ArtifactError(f"{path.relative_to(root)}: {exc}") from None
        problems.append(f"skipped {path.relative_to(root)}: {exc}")

    config: dict[str, Any] = {}
    if (root / "config.yaml").is_file():
        try:
            config = yaml.safe_load((root / "config.yaml").read_text()) or {}
        except yaml.YAMLError as exc:
            skip(root / "config.yaml", ArtifactError(f"invalid YAML ({str(exc).splitlines()[0]})"))
    metrics: dict[str, Any] = {}
    if (root / "metrics.json").is_file():
        try:
            metrics = flatten_metrics(json.loads((root / "metrics.json").read_text()))
        except json.JSONDecodeError as exc:
            skip(root / "metrics.json", ArtifactError(f"invalid JSON ({exc})"))
    art = root / "artifacts"
    meshes, used_textures = [], set()
    for path in sorted(art.glob("mesh*.npz")):
        name = "mesh" if path.stem == "mesh" else path.stem.removeprefix("mesh_")
        tex_path = art / ("texture.png" if name == "mesh" else f"texture_{name}.png")
        try:
            with np.load(path, allow_pickle=False) as npz:
                missing = [k for k in ("vertices", "faces") if k not in npz.files]
                if missing:
                    raise ArtifactError(f"missing {', '.join(missing)} (has {', '.join(npz.files)})")
                sal = {k: npz[k] for k in npz.files if k == "saliency" or k.startswith("saliency_")}
                uv = npz["uv"] if "uv" in npz.files else None
                tex = read_image(tex_path) if uv is not None and tex_path.is_file() else None
                optional = {k: npz[k] if k in npz.files else None for k in ("vertex_colors", "uv_faces")}
                meshes.append(make_mesh(name, npz["vertices"], npz["faces"], saliency=sal, uv=uv, texture=tex,
                                        **optional))
                if tex is not None:
                    used_textures.add(tex_path)
        except (OSError, ValueError) as exc:  # ShapeError and ArtifactError are ValueErrors
            skip(path, exc)
    cameras = None
    if (art / "cameras.json").is_file():
        try:
            cameras = make_rig(json.loads((art / "cameras.json").read_text()), root)
        except (ValueError, OSError) as exc:
            skip(art / "cameras.json", exc)
    panels = [(str(p.relative_to(root / "figures").with_suffix("")), p)
              for p in _images_in(root / "figures", recursive=True)]
    panels += [(p.stem, p) for p in sorted(art.glob("texture*.png")) if p not in used_textures]
    sequences: dict[str, tuple[Path, ...]] = {}
    frames = art / "frames"
    if _images_in(frames, recursive=False):
        sequences["frames"] = tuple(_images_in(frames, recursive=False))
    for sub in sorted(p for p in frames.glob("*") if p.is_dir()):
        if _images_in(sub, recursive=False):
            sequences[sub.name] = tuple(_images_in(sub, recursive=False))
    return RunContents(root, config if isinstance(config, dict) else {"config": config}, metrics,
                       tuple(meshes), cameras, tuple(panels), sequences, tuple(problems))


# --- writers for producers --------------------------------------------------------------------------


def _run_root(run: Any) -> Path:
    """The folder of a RunFolder (its ``root``) or of a path."""
    return Path(run) if isinstance(run, str | Path) else Path(run.root)


def _artifacts_dir(run: Any) -> Path:
    """A RunFolder's artifacts folder, or RUN/artifacts for a path."""
    return _run_root(run) / "artifacts"


def _png_bytes(image: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    return buf.getvalue()


def write_mesh(run: Any, vertices: Any, faces: Any, *, name: str = "mesh", saliency: Any = None,
               vertex_colors: Any = None, uv: Any = None, uv_faces: Any = None, texture: Any = None) -> Path:
    """Write ``artifacts/mesh.npz`` (or ``mesh_<name>.npz``) and its texture PNG, validated first.

    Args:
        run: a :class:`invisible.runs.RunFolder` or the run folder's path.
        vertices, faces, saliency, vertex_colors, uv, uv_faces, texture: as :func:`make_mesh` (tensors or
            arrays); ``saliency`` may be a mapping field -> values, written as ``saliency_<field>``
            (the field "saliency" is written as ``saliency``). With ``uv_faces`` the mesh is written split
            at its UV seams (one uv per vertex), with ``source_index`` (V,) naming each vertex's input vertex.

    Returns:
        The path of the ``.npz``.
    """
    from ..runs import atomic_write_bytes

    if name != "mesh" and not name.replace("_", "").isalnum():
        raise ShapeError(f"write_mesh: name {name!r} must be letters, digits and '_'")
    mesh = make_mesh(name, vertices, faces, saliency=saliency, vertex_colors=vertex_colors, uv=uv,
                     uv_faces=uv_faces, texture=texture)
    arrays: dict[str, np.ndarray] = {"vertices": mesh.vertices[0] if mesh.vertices.shape[0] == 1
                                     else mesh.vertices, "faces": mesh.faces}
    for key, values in mesh.saliency.items():
        arrays[key if key == "saliency" or key.startswith("saliency_") else f"saliency_{key}"] = (
            values[0] if values.shape[0] == 1 else values)
    if mesh.vertex_colors is not None:
        arrays["vertex_colors"] = mesh.vertex_colors
    if mesh.uv is not None:
        arrays["uv"] = mesh.uv
    if mesh.source_index is not None:
        arrays["source_index"] = mesh.source_index
    art = _artifacts_dir(run)
    if mesh.texture is not None:
        atomic_write_bytes(art / ("texture.png" if name == "mesh" else f"texture_{name}.png"),
                           _png_bytes(mesh.texture))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(art / ("mesh.npz" if name == "mesh" else f"mesh_{name}.npz"), buf.getvalue())


def _json_value(value: Any) -> Any:
    """NumPy arrays/scalars and tensors as plain lists/numbers for ``json.dumps``."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def write_cameras(run: Any, views: Sequence[Mapping[str, Any]], *, target: Sequence[float] = (0.0, 0.0, 0.0),
                  up: Sequence[float] = (0.0, 0.0, 1.0), fov_deg: float = 40.0, aspect: float = 1.0,
                  metric: str | None = None) -> Path:
    """Write ``artifacts/cameras.json`` (validated first; see the module docstring for a view's keys).

    Each view is a mapping with ``name``, ``position`` [x, y, z] metres or ``azimuth_deg``,
    ``elevation_deg``, ``distance``, optional ``metrics`` {name: number} and ``image`` (a path relative to
    the run folder, e.g. ``"figures/views/az030.png"``).
    """
    from ..runs import atomic_write_text

    spec = {"target": list(map(float, target)), "up": list(map(float, up)), "fov_deg": float(fov_deg),
            "aspect": float(aspect), "metric": metric, "views": [dict(v) for v in views]}
    root = _run_root(run)
    make_rig({**spec, "views": [{k: v for k, v in view.items() if k != "image"} for view in spec["views"]]},
             root)
    text = json.dumps(spec, indent=2, default=_json_value) + "\n"
    return atomic_write_text(_artifacts_dir(run) / "cameras.json", text)


def write_frame(run: Any, index: int, image: Any, sequence: str = "frames") -> Path:
    """Write frame ``index`` of a 2D sequence as ``artifacts/frames/<index:06d>.png`` (or under
    ``frames/<sequence>/``). ``image``: (3, H, W) float RGB 0..255 or (H, W, 3|4) uint8."""
    from ..runs import atomic_write_bytes
    from ._arrays import image_to_uint8

    if index < 0:
        raise ShapeError(f"write_frame: index must be >= 0, got {index}")
    folder = _artifacts_dir(run) / "frames"
    if sequence != "frames":
        folder = folder / sequence
    return atomic_write_bytes(folder / f"{index:06d}.png", _png_bytes(image_to_uint8(image, "frame")))
