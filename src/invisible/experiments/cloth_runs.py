"""Run folder of ``invisible dataset cloth``: the T-shirt simulated as cloth on one person's gait.

Writes into the run folder:

    - ``checkpoints/cloth/frame_*.npz``: the simulator's per-frame cache (particle positions and
      velocities); a rerun with more ``--frames`` resumes after the last frame done;
    - ``artifacts/tshirt_frames.npz``: ``vertices`` (T, G, 3) float32 metres over the T-shirt's own
      vertices, ``faces`` (Fg, 3), ``uv`` (G, 2) (v up), ``body_vertices`` (T, V, 3) and ``fps``;
    - ``metrics.json`` (:class:`invisible.bodies.cloth.ClothReport` in mm and %) and ``frames.csv``
      (penetration, largest strain and wall time of each frame).

Convention:
    Metres and seconds in the arrays; the metrics say their unit in their names.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .._checks import InvisibleError

__all__ = ["ClothRunError", "simulate_cloth_command"]


class ClothRunError(InvisibleError, ValueError):
    """A setting of ``invisible dataset cloth`` cannot be used; the message says why."""


def simulate_cloth_command(
    out: str | Path,
    motion: str = "run",
    frames: int = 30,
    cycle_frames: int = 30,
    person: int = 0,
    people_seed: int = 0,
    substeps: int = 10,
    iterations: int = 10,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Simulate the T-shirt on person ``person`` of ``ten_people(people_seed)`` playing a gait.

    Args:
        motion: a gait of :data:`invisible.bodies.GAITS` (``"walk"`` or ``"run"``, or ``"walking"``,
            ``"running"``).
        frames: frames to simulate (>= 2), looping over a cycle of ``cycle_frames`` frames.
        substeps, iterations: :class:`invisible.bodies.cloth.ClothSettings`.
    Returns:
        the metrics (also in ``metrics.json``).
    """
    from ..bodies import (
        GAIT_ALIASES,
        GAITS,
        gait_frames,
        load_body_model,
        phenotype_tensor,
        ten_people,
        tshirt,
    )
    from ..bodies.cloth import ClothSettings, cloth_report, edge_strain, simulate_motion
    from ..runs import RunFolder, atomic_write_bytes

    motion = GAIT_ALIASES.get(motion, motion)
    if motion not in GAITS:
        raise ClothRunError(f"motion: expected one of {', '.join(GAITS)}, got {motion!r}")
    if int(frames) < 2 or int(cycle_frames) < 2:
        raise ClothRunError(f"frames/cycle_frames: expected at least 2, got {frames}, {cycle_frames}")
    if not 0 <= int(person) < 10:
        raise ClothRunError(f"person: expected an index 0..9 of the ten people, got {person}")
    settings = ClothSettings(substeps=int(substeps), iterations=int(iterations))
    config = {
        "command": "dataset cloth",
        "motion": motion,
        "frames": int(frames),
        "cycle_frames": int(cycle_frames),
        "person": int(person),
        "people_seed": int(people_seed),
        "settings": asdict(settings),
    }
    run = RunFolder(out, config, resume_ignore=("frames",))
    model = load_body_model()
    who = ten_people(seed=int(people_seed))[int(person)]
    gait = gait_frames(motion, int(frames), int(cycle_frames))
    cached = len(list((run.checkpoints / "cloth").glob("frame_*.npz")))
    sim, bodies = simulate_motion(
        model,
        phenotype_tensor([who], model.dtype),
        gait,
        tshirt(model),
        settings,
        cache_dir=run.checkpoints / "cloth",
        progress=progress,
    )
    report = cloth_report(sim, bodies, model.faces)
    strain = edge_strain(sim.vertices, sim.rest, sim.faces)  # (T, E), against the rest shape
    buf = io.BytesIO()
    np.savez(
        buf,
        vertices=sim.vertices.numpy().astype(np.float32),
        faces=sim.faces.numpy(),
        uv=sim.uv.numpy().astype(np.float32),
        body_vertices=bodies.numpy().astype(np.float32),
        fps=np.float64(sim.fps),
    )
    atomic_write_bytes(run.artifacts / "tshirt_frames.npz", buf.getvalue())
    rows = [
        {
            "frame": t,
            "penetration_mm": 1000.0 * report.penetration_m[t],
            "max_strain_percent": 100.0 * float(strain[t].max()),
            "seconds": float(sim.frame_time_s[t]),
        }
        for t in range(sim.num_frames)
    ]
    run.write_csv("frames.csv", rows)
    metrics = {
        "person": who.name,
        "frames": sim.num_frames,
        "fps": sim.fps,
        "garment_vertices": int(sim.vertices.shape[1]),
        "max_penetration_mm": 1000.0 * report.max_penetration_m,
        "max_stretch_percent": 100.0 * report.max_stretch,
        "p99_stretch_percent": 100.0 * report.p99_stretch,
        "mean_abs_strain_percent": 100.0 * report.mean_abs_strain,
        "mean_frame_time_s": report.mean_frame_time_s,
        "mean_projected_per_frame": report.mean_projected,
        "max_projection_mm": 1000.0 * report.max_projection_m,
        "frames_from_cache": min(cached, sim.num_frames),
    }
    run.write_json("metrics.json", metrics)
    line = (
        f"{sim.num_frames} frames ({metrics['frames_from_cache']} from the cache, "
        f"{report.mean_frame_time_s:.2f} s/frame): max penetration {metrics['max_penetration_mm']:.2f} mm, "
        f"max stretch {metrics['max_stretch_percent']:.1f} % (99th percentile "
        f"{metrics['p99_stretch_percent']:.1f} %)"
    )
    run.log(line)
    if log:
        log(line)
    return metrics
