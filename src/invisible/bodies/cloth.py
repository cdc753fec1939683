"""Cloth simulation of a garment on a moving body with Newton (VBD on Warp; CPU or GPU).

The garment (:mod:`invisible.bodies.garment`) starts as the skinned garment of the first frame and
is then simulated as cloth: one particle per body vertex under it (UV-seam duplicates welded, so the
cloth does not tear along seams), an StVK membrane per triangle and a bending element per interior
edge (Newton's vertex block descent solver, graph-coloured Gauss-Seidel: stable at cloth stiffness
with milligram particles, where Newton's Jacobi XPBD diverges), gravity, and contact with the body
mesh, whose vertices move from frame to frame (linearly interpolated across the substeps, with
their velocities, so contact friction drags the cloth along). The rest shape is the skinned garment
of frame 0; the cloth starts from it pushed out of the skin's folds. After every frame, particles
inside the body's volume are projected out of it and lose their velocity into it
(:attr:`ClothSettings.project_clearance_m`): the contact alone leaves the inner sleeves up to 2 cm
deep where linear blend skinning sinks the swinging arm into the torso. The output keeps the garment's
topology and UVs: frame ``t`` is a (G, 3) array over the garment's own (UV-split) vertices.

    sim = simulate_motion(model, person, run_cycle(30), cache_dir="cache/run")   # ClothFrames
    report = cloth_report(sim, body_vertices, model.faces)                       # ClothReport

Convention:
    Metres, seconds, kilograms; anny's frame (Z up, gravity along -Z, the person faces -Y).

Needs the optional extra ``[cloth]`` (PyPI ``newton``, which brings ``warp-lang``); Warp compiles its
kernels the first time (minutes on a loaded CPU) and caches them in ``~/.cache/warp``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from .._checks import InvisibleError
from ._errors import BodyInputError
from .garment import Garment

__all__ = [
    "ClothError",
    "ClothFrames",
    "ClothReport",
    "ClothSettings",
    "cloth_report",
    "edge_strain",
    "project_outside",
    "simulate_garment",
    "simulate_motion",
]


class ClothError(InvisibleError, RuntimeError):
    """The cloth simulator is missing or a cache does not match the simulation asked for."""


@dataclass(frozen=True)
class ClothSettings:
    """Settings of the cloth simulation (SI units)."""

    substeps: int = 10
    """Solver steps per motion frame."""
    iterations: int = 10
    """VBD iterations per substep."""
    density_kg_m2: float = 0.15
    """Areal density of the fabric (a T-shirt jersey is about 0.15 kg/m^2)."""
    stretch_ke: float = 1.0e4
    """Membrane (StVK) stretch stiffness, Pa*m (N/m): Lame mu of the triangles."""
    area_ka: float = 1.0e4
    """Membrane area stiffness (Lame lambda of the triangles), N/m."""
    stretch_kd: float = 1.0e-6
    """Membrane damping (Newton's ``tri_kd``)."""
    bend_ke: float = 1.0e-4
    """Bending stiffness over each interior edge, N*m."""
    bend_kd: float = 1.0e-6
    """Bending damping (Newton's ``edge_kd``)."""
    particle_radius_m: float = 0.003
    """Contact radius of each cloth particle: the cloth keeps this far from the skin."""
    contact_margin_m: float = 0.01
    """Distance within which body contacts are generated (metres)."""
    contact_ke: float = 1.0e5
    """Penalty stiffness of cloth-body contact, N/m."""
    contact_kd: float = 1.0e-4
    """Damping of cloth-body contact (Newton's ``soft_contact_kd``)."""
    friction: float = 0.6
    """Coulomb friction between cloth and skin."""
    project_clearance_m: float = 0.001
    """After every frame, particles inside the body's volume or closer than this to its surface are moved
    out to this clearance (:func:`invisible.bodies.geometry.push_outside`: the winding number tells inside
    from outside, robust where the skinned body intersects itself, e.g. where a swinging arm meets the
    torso), and the part of their velocity into the body (relative to the skin's) is removed, so the
    simulation goes on from outside the body. 0 turns it off."""
    settle_frames: int = 0
    """Frames of rest on the first body pose before the motion starts; frame 0 is then the settled
    garment instead of the skinned one."""
    device: str = "cpu"
    """Warp device, e.g. ``"cpu"`` or ``"cuda:0"``."""

    def __post_init__(self) -> None:
        if int(self.substeps) < 1 or int(self.iterations) < 1:
            raise BodyInputError(
                f"substeps/iterations: expected >= 1, got {self.substeps}, {self.iterations}"
            )
        for name in ("density_kg_m2", "stretch_ke", "particle_radius_m"):
            if not float(getattr(self, name)) > 0:
                raise BodyInputError(f"{name}: expected a positive value, got {getattr(self, name)}")
        if not float(self.project_clearance_m) >= 0:
            raise BodyInputError(
                f"project_clearance_m: expected >= 0 metres (0: no projection), got "
                f"{self.project_clearance_m}"
            )
        if int(self.settle_frames) < 0:
            raise BodyInputError(f"settle_frames: expected >= 0, got {self.settle_frames}")


@dataclass(frozen=True, eq=False)
class ClothFrames:
    """Simulated garment frames.

    Attributes:
        vertices: (T, G, 3) float32 garment vertices per frame, metres (the garment's topology).
        faces: (Fg, 3) int64 garment triangles; uv: (G, 2) its texture coordinates (unchanged).
        fps: frames per second of the motion.
        frame_time_s: (T,) wall-clock seconds spent simulating each frame when it was simulated (read
            back from the cache for cached frames; 0 for frame 0, the start).
        projected: (T,) int64 particles moved out of the body after each frame
            (:attr:`ClothSettings.project_clearance_m`), or None where not recorded.
        projection_m: (T,) float64 the largest such move in each frame, metres, or None.
        rest: (G, 3) the cloth's rest shape (the skinned garment of frame 0 before it is pushed out of the
            skin's folds, which can merge neighbouring vertices), or None: then frame 0 is the rest shape.
    """

    vertices: torch.Tensor
    faces: torch.Tensor
    uv: torch.Tensor
    fps: float
    frame_time_s: torch.Tensor
    projected: torch.Tensor | None = field(default=None)
    projection_m: torch.Tensor | None = field(default=None)
    rest: torch.Tensor | None = field(default=None)

    @property
    def num_frames(self) -> int:
        return int(self.vertices.shape[0])


@dataclass(frozen=True)
class ClothReport:
    """The checks of a simulation.

    Attributes:
        max_penetration_m: deepest garment vertex inside the body over all frames, metres (0 if none).
        penetration_m: (T,) per frame.
        max_stretch: largest edge strain (length / rest length - 1) over all frames.
        p99_stretch: its 99th percentile over all edges and frames.
        mean_abs_strain: mean |strain| over all edges and frames.
        mean_frame_time_s: mean simulation wall time per simulated frame, seconds.
        mean_projected: mean particles moved out of the body per simulated frame (0 if not recorded).
        max_projection_m: the largest such move, metres.
    """

    max_penetration_m: float
    penetration_m: tuple[float, ...]
    max_stretch: float
    p99_stretch: float
    mean_abs_strain: float
    mean_frame_time_s: float
    mean_projected: float = 0.0
    max_projection_m: float = 0.0


def _newton():
    try:
        import newton
        import warp as wp
    except ImportError as e:  # pragma: no cover - depends on the installed extras
        raise ClothError(f"cloth simulation needs Newton: pip install 'invisible[cloth]' ({e})") from None
    wp.config.quiet = True
    return newton, wp


def _weld(garment: Garment) -> tuple[torch.Tensor, torch.Tensor]:
    """(P,) body vertex of each particle and (G,) particle of each garment vertex (seams welded)."""
    body_vertex, inverse = torch.unique(garment.body_vertex.cpu(), return_inverse=True)
    return body_vertex, inverse


def _unique_edges(tris: np.ndarray) -> np.ndarray:
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def edge_strain(vertices: torch.Tensor, rest: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Strain (T, E) ``length / rest_length - 1`` of each unique mesh edge.

    Args:
        vertices: (T, G, 3) metres; rest: (G, 3) the rest shape; faces: (F, 3) int64.
    """
    if vertices.dim() != 3 or rest.shape != vertices.shape[1:]:
        raise BodyInputError(
            f"vertices/rest: expected (T, G, 3) and (G, 3), got {tuple(vertices.shape)}, {tuple(rest.shape)}"
        )
    e = torch.as_tensor(_unique_edges(faces.cpu().numpy()), device=vertices.device)
    rest_len = (rest[e[:, 0]] - rest[e[:, 1]]).norm(dim=-1).clamp_min(1e-9)
    length = (vertices[:, e[:, 0]] - vertices[:, e[:, 1]]).norm(dim=-1)
    return length / rest_len - 1.0


def _digest(*arrays, extra: str = "") -> str:
    h = hashlib.sha256(extra.encode())
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


_CACHE_VERSION = 2
"""Part of the cache key; bumped when the same settings give other frames (2: the per-frame projection)."""


@dataclass(frozen=True)
class _Frame:
    """One simulated frame: particle positions and velocities (P, 3) float32, the wall seconds it took, and
    the particles moved out of the body after it (count, largest move in metres)."""

    q: np.ndarray
    qd: np.ndarray
    seconds: float
    projected: int = 0
    projection_m: float = 0.0


def _save_frame(path: Path, f: _Frame, body: str) -> None:
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, q=f.q, qd=f.qd, seconds=np.float64(f.seconds), body=np.array(body),
             projected=np.int64(f.projected), projection_m=np.float64(f.projection_m))
    os.replace(tmp, path)


def _load_frame(path: Path) -> tuple[_Frame, str]:
    with np.load(path) as z:
        frame = _Frame(z["q"], z["qd"], float(z["seconds"]), int(z["projected"]), float(z["projection_m"]))
        return frame, str(z["body"])


def project_outside(
    q: np.ndarray, qd: np.ndarray, body: np.ndarray, body_velocity: np.ndarray, faces: torch.Tensor,
    clearance: float,
) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Particles moved out of the body's volume to ``clearance``, with no velocity into the body.

    Particles inside the (self-intersecting) body or closer than ``clearance`` to its surface move out
    (:func:`invisible.bodies.geometry.push_outside`); for each moved one, the component of its velocity
    relative to the nearest body vertex's along the move's direction is clamped to >= 0 (it no longer
    moves into the skin, and keeps any speed away from it).

    Args:
        q, qd: (P, 3) particle positions (metres) and velocities (m/s); body, body_velocity: (V, 3) the body
            mesh's vertices and their velocities; faces: (F, 3) int64 body triangles; clearance: metres.
    Returns:
        (positions, velocities) (P, 3) float32, the number of particles moved and the largest move (metres).
    """
    from .geometry import push_outside

    p = torch.from_numpy(np.asarray(q, dtype=np.float32))
    b = torch.from_numpy(np.asarray(body, dtype=np.float32))
    with torch.no_grad():
        out = push_outside(p, b, faces, float(clearance))
    dist = (out - p).norm(dim=-1)
    moved = torch.nonzero(dist > 0)[:, 0]
    v = torch.from_numpy(np.array(qd, dtype=np.float32))
    if moved.numel():
        n = (out[moved] - p[moved]) / dist[moved, None]  # (M, 3) out of the body
        nearest = torch.cdist(out[moved], b).argmin(1)
        skin = torch.from_numpy(np.asarray(body_velocity, dtype=np.float32))[nearest]
        into = ((v[moved] - skin) * n).sum(-1, keepdim=True).clamp_max(0.0)
        v[moved] = v[moved] - into * n
    return out.numpy(), v.numpy(), int(moved.numel()), float(dist.max()) if dist.numel() else 0.0


class _Sim:
    """The Newton model of one garment on one moving body (positions as float32 numpy arrays)."""

    def __init__(self, rest: np.ndarray, tris: np.ndarray, body0: np.ndarray, faces: np.ndarray, s):
        newton, wp = _newton()
        self.wp, self.s = wp, s
        b = newton.ModelBuilder()
        b.add_cloth_mesh(
            pos=wp.vec3(0.0, 0.0, 0.0),
            rot=wp.quat_identity(),
            scale=1.0,
            vel=wp.vec3(0.0, 0.0, 0.0),
            vertices=[wp.vec3(*p) for p in rest.tolist()],
            indices=tris.reshape(-1).tolist(),
            density=float(s.density_kg_m2),
            tri_ke=float(s.stretch_ke),
            tri_ka=float(s.area_ka),
            tri_kd=float(s.stretch_kd),
            edge_ke=float(s.bend_ke),
            edge_kd=float(s.bend_kd),
            particle_radius=float(s.particle_radius_m),
        )
        b.color(include_bending=True)
        cfg = b.default_shape_cfg.copy()
        cfg.mu = float(s.friction)
        self.body_mesh = newton.Mesh(
            body0.astype(np.float32), faces.reshape(-1).astype(np.int32), compute_inertia=False
        )
        # The body folds into itself where limbs touch, so a ray-parity inside test (what Newton uses
        # for a watertight mesh) flips there: take the side from the surface normal near each particle.
        self.body_mesh._is_watertight = False
        b.add_shape_mesh(body=-1, mesh=self.body_mesh, cfg=cfg)
        with wp.ScopedDevice(s.device):
            model = b.finalize(device=s.device)
        # The body moves: let contacts anywhere within a generous box around the first pose.
        lo, hi = model.shape_collision_aabb_lower.numpy(), model.shape_collision_aabb_upper.numpy()
        model.shape_collision_aabb_lower.assign(lo - 2.0)
        model.shape_collision_aabb_upper.assign(hi + 2.0)
        model.soft_contact_ke = float(s.contact_ke)
        model.soft_contact_kd = float(s.contact_kd)
        model.soft_contact_mu = float(s.friction)
        self.model = model
        self.solver = newton.solvers.SolverVBD(model, iterations=int(s.iterations))
        self.state0, self.state1 = model.state(), model.state()
        self.control = model.control()
        self.pipeline = newton.CollisionPipeline(model, soft_contact_gap=float(s.contact_margin_m))
        self.contacts = self.pipeline.contacts()
        self.mesh = self.body_mesh.mesh  # the simulation-ready warp.Mesh (points, velocities)

    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        self.state0.particle_q.assign(q.astype(np.float32))
        self.state0.particle_qd.assign(qd.astype(np.float32))

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.state0.particle_q.numpy().copy(), self.state0.particle_qd.numpy().copy()

    def frame(self, body_a: np.ndarray, body_b: np.ndarray, frame_dt: float) -> None:
        """Advance one frame while the body moves from ``body_a`` to ``body_b`` (both (V, 3))."""
        n = int(self.s.substeps)
        dt = frame_dt / n
        vel = ((body_b - body_a) / frame_dt).astype(np.float32)
        self.mesh.velocities.assign(vel)
        for k in range(n):
            self.mesh.points.assign((body_a + (k + 1) / n * (body_b - body_a)).astype(np.float32))
            self.mesh.refit()
            self.state0.clear_forces()
            self.pipeline.collide(self.state0, self.contacts)
            self.solver.step(self.state0, self.state1, self.control, self.contacts, dt)
            self.state0, self.state1 = self.state1, self.state0


def simulate_garment(
    body_vertices: torch.Tensor,
    body_faces: torch.Tensor,
    garment: Garment,
    fps: float,
    settings: ClothSettings | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = True,
) -> ClothFrames:
    """Simulate ``garment`` as cloth on a body moving through frames.

    Frame 0 is the skinned garment on the first body (pushed out of skin folds); each later frame
    is simulated from the previous one, then projected out of the body
    (:attr:`ClothSettings.project_clearance_m`). With ``cache_dir``, every frame's particle positions and
    velocities are written there as it is done (``frame_00012.npz``, atomically, with a digest of
    that frame's body), and a later call resumes after the last cached frame whose body matches (a
    longer motion with the same start reuses the frames already done).

    Args:
        body_vertices: (T, V, 3) the posed body in each frame, metres (T >= 1).
        body_faces: (F, 3) int64 body triangles (counter-clockwise from outside).
        garment: the garment (:func:`invisible.bodies.tshirt`), cut from this body's topology.
        fps: frames per second of the motion (the frame time step is 1 / fps seconds).
        settings: :class:`ClothSettings` (defaults if None).
        cache_dir: folder for the per-frame cache (resumable), or None.
        progress: show a progress bar.
    Returns:
        :class:`ClothFrames` with (T, G, 3) vertices over the garment's own vertices.
    Raises:
        BodyInputError: on wrong shapes or a non-positive fps; ClothError: if Newton is missing or
            ``cache_dir`` holds a different simulation.
    """
    s = settings or ClothSettings()
    if body_vertices.dim() != 3 or body_vertices.shape[-1] != 3 or body_vertices.shape[0] < 1:
        raise BodyInputError(f"body_vertices: expected (T, V, 3) metres, got {tuple(body_vertices.shape)}")
    if not float(fps) > 0:
        raise BodyInputError(f"fps: expected a positive frame rate, got {fps}")
    if int(garment.body_vertex.max()) >= body_vertices.shape[1]:
        raise BodyInputError(f"garment: cut from a body with more than {body_vertices.shape[1]} vertices")
    bodies = body_vertices.detach().to("cpu", torch.float32)
    faces = body_faces.detach().cpu()
    particle_body, inverse = _weld(garment)
    g_faces = garment.faces.cpu()
    tris = inverse[g_faces].numpy().astype(np.int32)  # (Fg, 3) over the particles

    with torch.no_grad():
        rest = garment.vertices(bodies[:1], faces)[0]  # (G, 3) the rest shape
        start = garment.vertices(bodies[:1], faces, resolve=True)[0]  # (G, 3) out of the skin's folds
    # Welded particles take the mean of their (identical up to rounding) seam copies.
    p = particle_body.shape[0]
    count = torch.bincount(inverse, minlength=p)[:, None]
    rest_p = (torch.zeros(p, 3).index_add_(0, inverse, rest) / count).numpy()
    start_p = (torch.zeros(p, 3).index_add_(0, inverse, start) / count).numpy()

    bodies_np = bodies.numpy()
    faces_np = faces.numpy()
    t_total = bodies_np.shape[0]
    frame_dt = 1.0 / float(fps)
    cache = Path(cache_dir) if cache_dir is not None else None
    # The cache holds one garment, body topology and settings; each frame records the body it ran on,
    # so a longer or changed motion reuses the frames up to the first body that differs.
    key = _digest(
        faces_np,
        garment.body_vertex.cpu().numpy(),
        garment.faces.cpu().numpy(),
        extra=json.dumps(
            {"settings": asdict(s), "fps": float(fps), "offset_m": garment.offset_m, "garment": garment.name,
             "version": _CACHE_VERSION},
            sort_keys=True,
        ),
    )
    body_keys = [_digest(b) for b in bodies_np]
    done: list[_Frame] = []
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        meta = cache / "cloth.json"
        if meta.exists():
            old = json.loads(meta.read_text())
            if old.get("key") != key:
                raise ClothError(
                    f"{cache}: holds a different cloth simulation (key {old.get('key')}, expected {key}; an"
                    " older version or other settings); use another cache_dir or delete it"
                )
        else:
            tmp = meta.with_name("cloth.json.tmp")
            tmp.write_text(json.dumps({"key": key, "settings": asdict(s), "fps": float(fps)}, indent=1))
            os.replace(tmp, meta)
        for t in range(t_total):
            f = cache / f"frame_{t:05d}.npz"
            if not f.exists():
                break
            frame, body_key = _load_frame(f)
            if body_key != body_keys[t]:
                break
            done.append(frame)

    bar = None
    if progress and len(done) < t_total:
        from tqdm.auto import tqdm

        bar = tqdm(total=t_total, initial=len(done), desc="simulate cloth", unit="frame", leave=False)
    if len(done) < t_total:
        sim = _Sim(rest_p, tris, bodies_np[0], faces_np, s)
        if done:
            sim.set_state(done[-1].q, done[-1].qd)
        else:
            sim.set_state(start_p, np.zeros_like(start_p))
            for _ in range(int(s.settle_frames)):
                sim.frame(bodies_np[0], bodies_np[0], frame_dt)
            q, qd = sim.state()
            if s.settle_frames == 0:
                q = start_p.astype(np.float32)
            done.append(_Frame(q, qd, 0.0))
            if cache is not None:
                _save_frame(cache / "frame_00000.npz", done[-1], body_keys[0])
            if bar is not None:
                bar.update(1)
        for t in range(len(done), t_total):
            t0 = time.perf_counter()
            sim.frame(bodies_np[t - 1], bodies_np[t], frame_dt)
            q, qd = sim.state()
            moved, move = 0, 0.0
            if s.project_clearance_m > 0:
                skin = (bodies_np[t] - bodies_np[t - 1]) / frame_dt  # (V, 3) m/s
                q, qd, moved, move = project_outside(q, qd, bodies_np[t], skin, faces, s.project_clearance_m)
                sim.set_state(q, qd)
            done.append(_Frame(q, qd, time.perf_counter() - t0, moved, move))
            if cache is not None:
                _save_frame(cache / f"frame_{t:05d}.npz", done[-1], body_keys[t])
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    q_all = torch.from_numpy(np.stack([d.q for d in done]))  # (T, P, 3)
    return ClothFrames(
        vertices=q_all[:, inverse],
        faces=g_faces,
        uv=garment.uv.cpu(),
        fps=float(fps),
        frame_time_s=torch.tensor([d.seconds for d in done], dtype=torch.float64),
        projected=torch.tensor([d.projected for d in done], dtype=torch.int64),
        projection_m=torch.tensor([d.projection_m for d in done], dtype=torch.float64),
        rest=torch.from_numpy(rest_p)[inverse],
    )


def simulate_motion(
    model,
    phenotypes: torch.Tensor,
    motion,
    garment: Garment | None = None,
    settings: ClothSettings | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = True,
) -> tuple[ClothFrames, torch.Tensor]:
    """Simulate a garment (the T-shirt by default) on one person playing a motion.

    Args:
        model: :func:`invisible.bodies.load_body_model`.
        phenotypes: (1, 6) the person's sliders (:func:`invisible.bodies.phenotype_tensor`).
        motion: :class:`invisible.bodies.Motion`, e.g. :func:`invisible.bodies.run_cycle`.
    Returns:
        (:class:`ClothFrames`, the (T, V, 3) posed body vertices in metres).
    """
    from .garment import tshirt
    from .posing import pose_bodies

    if phenotypes.dim() != 2 or phenotypes.shape[0] != 1:
        got = tuple(phenotypes.shape)
        raise BodyInputError(f"phenotypes: expected (1, 6) sliders of one person, got {got}")
    garment = garment if garment is not None else tshirt(model)
    with torch.no_grad():
        body = pose_bodies(model, phenotypes.expand(motion.num_frames, -1), motion.angles, motion.translation)
    frames = simulate_garment(body.vertices, model.faces, garment, motion.fps, settings, cache_dir, progress)
    return frames, body.vertices


def cloth_report(frames: ClothFrames, body_vertices: torch.Tensor, body_faces: torch.Tensor) -> ClothReport:
    """Penetration of the body, stretch, frame time and the projection's moves of a simulation.

    The penetration of a frame is the distance to the body's surface of the deepest garment vertex inside
    the body's volume: inside where the winding number is above 0.5
    (:func:`invisible.bodies.signed_distance` with ``sign="winding"``), which holds where the skinned body
    intersects itself (the surface normal's sign calls points in a crease between two parts, e.g. the
    crotch, inside, and points inside one part near another's buried surface outside).

    Args:
        frames: :func:`simulate_garment`'s output; body_vertices: (T, V, 3) the bodies it ran on.
    """
    if body_vertices.shape[0] != frames.num_frames:
        raise BodyInputError(
            f"body_vertices: expected {frames.num_frames} frames, got {body_vertices.shape[0]}"
        )
    from .geometry import signed_distance

    depth = []
    with torch.no_grad():
        for t in range(frames.num_frames):
            sd = signed_distance(
                frames.vertices[t].float(), body_vertices[t].float().cpu(), body_faces.cpu(), sign="winding"
            )
            depth.append(float((-sd).clamp_min(0.0).max()))
        rest = frames.rest if frames.rest is not None else frames.vertices[0]
        strain = edge_strain(frames.vertices[1:], rest.to(frames.vertices), frames.faces)
    flat = strain.flatten()
    simulated = frames.frame_time_s[1:]
    simulated = simulated[simulated > 0]
    projected = frames.projected[1:].double() if frames.projected is not None else torch.zeros(0)
    projection = frames.projection_m if frames.projection_m is not None else torch.zeros(0)
    return ClothReport(
        max_penetration_m=max(depth),
        penetration_m=tuple(depth),
        max_stretch=float(strain.max()) if strain.numel() else 0.0,
        p99_stretch=float(flat.kthvalue(max(1, math.ceil(0.99 * flat.numel()))).values)
        if flat.numel()
        else 0.0,
        mean_abs_strain=float(strain.abs().mean()) if strain.numel() else 0.0,
        mean_frame_time_s=float(simulated.mean()) if simulated.numel() else 0.0,
        mean_projected=float(projected.mean()) if projected.numel() else 0.0,
        max_projection_m=float(projection.max()) if projection.numel() else 0.0,
    )
