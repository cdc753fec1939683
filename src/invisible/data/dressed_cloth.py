"""Garment sources of dressed-people motion datasets: where the T-shirt's vertices come from.

A garment source maps a sample's draws (:class:`invisible.data.dressed.DressedView`) to garment vertex
overrides ``{"tshirt": (1, G, 3) metres}`` for :func:`invisible.data.dressed.render_layers`, or None for the
garments skinned to the body. ``simulated``: the T-shirt simulated as cloth with Newton
(:func:`invisible.bodies.cloth.simulate_motion`) on each person playing the dataset's gait from its skinned
start, one simulation per person over ``warmup + frames`` frames.

Files in the dataset folder (each written to a temporary name, then renamed):

    - ``checkpoints/cloth/person_XX/frame_*.npz``: the simulator's per-frame cache (resumable);
    - ``garments/person_XX.npz``: ``tshirt`` (P, G, 3) float32, the T-shirt's vertices in each pool frame
      (frame ``warmup`` on), over the T-shirt's own vertices (its faces and UVs are
      :func:`invisible.bodies.tshirt`'s);
    - ``cloth.json``: the checks per person (deepest penetration of the body, edge stretch, mean distance from
      the skinned T-shirt, seconds per simulated frame, the particles moved out of the body after each frame
      and the largest move) and their worst / mean over the people.

Convention:
    Metres and seconds in the arrays; the checks say their unit in their names.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from ..bodies import Person
from .dressed import DressedConfig, DressedMotion, DressedView, motion_frames

__all__ = ["cloth_settings", "garment_source", "load_garment_frames", "simulate_tshirts", "simulated_tshirt"]

GarmentSource = Callable[[DressedView], "dict[str, torch.Tensor] | None"]


def _garment_path(root: Path, person: int) -> Path:
    return root / "garments" / f"person_{int(person):02d}.npz"


def load_garment_frames(root: str | Path, person: int) -> torch.Tensor:
    """(P, G, 3) float32 simulated T-shirt vertices of ``person`` in each pool frame of a dataset folder."""
    from .dressed import DressedDatasetError

    path = _garment_path(Path(root), person)
    if not path.is_file():
        raise DressedDatasetError(f"{path}: missing; rerun the dataset command to simulate person {person}")
    with np.load(path) as z:
        return torch.from_numpy(z["tshirt"].astype(np.float32))


def cloth_settings(motion: DressedMotion):
    """The :class:`invisible.bodies.cloth.ClothSettings` a motion dataset simulates its T-shirts with."""
    from ..bodies.cloth import ClothSettings

    return ClothSettings(substeps=int(motion.substeps), iterations=int(motion.iterations))


def simulated_tshirt(
    model,
    person: Person,
    gait: str,
    frames: int,
    motion: DressedMotion,
    cache_dir: str | Path | None = None,
    progress: bool = True,
):
    """The T-shirt simulated as a motion dataset's are (``motion``'s solver settings and warm-up) on a
    person outside the dataset playing one cycle of ``gait`` in ``frames`` frames.

    The simulation plays ``motion.warmup + frames`` frames of the cycle, looping; the first ``warmup``
    frames let the cloth leave its skinned start and are dropped, so the frames returned play the cycle
    from phase ``warmup / frames`` on.

    Returns:
        (body vertices (frames, V, 3), T-shirt vertices (frames, G, 3), both metres, the
        :class:`invisible.bodies.cloth.ClothReport` of the whole simulation).
    """
    from ..bodies import gait_frames, phenotype_tensor, tshirt
    from ..bodies.cloth import cloth_report, simulate_motion

    w = int(motion.warmup)
    played = gait_frames(gait, w + int(frames), int(frames), dtype=torch.float64)
    sim, bodies = simulate_motion(
        model, phenotype_tensor([person], model.dtype), played, tshirt(model), cloth_settings(motion),
        cache_dir=cache_dir, progress=progress,
    )
    return bodies[w:], sim.vertices[w:].to(bodies.dtype), cloth_report(sim, bodies, model.faces)


def simulate_tshirts(
    model,
    motion: DressedMotion,
    people: Mapping[int, Person],
    root: str | Path,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict[int, dict]:
    """Simulate the T-shirt on each person of ``people`` (``{index in the dataset: Person}``) playing
    ``motion`` (:func:`invisible.data.dressed.motion_frames`).

    Writes ``garments/person_XX.npz`` and the checks into ``cloth.json`` of ``root`` (see the module
    docstring); people whose garment file and checks exist are skipped.

    Returns:
        ``{person index: checks}`` of every person in ``cloth.json``.
    """
    from ..bodies import phenotype_tensor, tshirt
    from ..bodies.cloth import cloth_report, simulate_motion
    from ..runs import atomic_write_bytes, atomic_write_text

    m = motion
    root = Path(root)
    (root / "garments").mkdir(exist_ok=True)
    report_path = root / "cloth.json"
    checks = {int(k): v for k, v in json.loads(report_path.read_text())["people"].items()} if (
        report_path.is_file()
    ) else {}
    settings = cloth_settings(m)
    frames_played = motion_frames(m)
    garment = tshirt(model)
    for p in sorted(people):
        if _garment_path(root, p).is_file() and p in checks:
            continue
        frames, bodies = simulate_motion(
            model,
            phenotype_tensor([people[p]], model.dtype),
            frames_played,
            garment,
            settings,
            cache_dir=root / "checkpoints" / "cloth" / f"person_{p:02d}",
            progress=progress,
        )
        report = cloth_report(frames, bodies, model.faces)
        with torch.no_grad():
            skinned = garment.vertices(bodies, model.faces)  # (T, G, 3)
        gap = (frames.vertices - skinned.to(frames.vertices)).norm(dim=-1)[m.warmup :]  # (P, G)
        checks[p] = {
            "person": people[p].name,
            "frames_simulated": frames.num_frames,
            "max_penetration_mm": 1000.0 * report.max_penetration_m,
            "max_stretch_percent": 100.0 * report.max_stretch,
            "p99_stretch_percent": 100.0 * report.p99_stretch,
            "mean_abs_strain_percent": 100.0 * report.mean_abs_strain,
            "mean_frame_time_s": report.mean_frame_time_s,
            "mean_gap_to_skinned_mm": 1000.0 * float(gap.mean()),
            "mean_projected_per_frame": report.mean_projected,
            "max_projection_mm": 1000.0 * report.max_projection_m,
        }
        buf = io.BytesIO()
        np.savez_compressed(buf, tshirt=frames.vertices[m.warmup :].numpy().astype(np.float32))
        atomic_write_bytes(_garment_path(root, p), buf.getvalue())
        rows = list(checks.values())
        summary = {
            "max_penetration_mm": max(r["max_penetration_mm"] for r in rows),
            "max_stretch_percent": max(r["max_stretch_percent"] for r in rows),
            "p99_stretch_percent": max(r["p99_stretch_percent"] for r in rows),
            "mean_frame_time_s": float(np.mean([r["mean_frame_time_s"] for r in rows])),
            "mean_gap_to_skinned_mm": float(np.mean([r["mean_gap_to_skinned_mm"] for r in rows])),
        }
        doc = {"motion": asdict(m), "settings": asdict(settings),
               "summary": summary, "people": {str(k): v for k, v in sorted(checks.items())}}
        atomic_write_text(report_path, json.dumps(doc, indent=1) + "\n")
        line = (
            f"cloth {people[p].name}: {frames.num_frames} frames, {report.mean_frame_time_s:.2f} s/frame, "
            f"max penetration {checks[p]['max_penetration_mm']:.2f} mm, max stretch "
            f"{checks[p]['max_stretch_percent']:.1f} % (99th percentile "
            f"{checks[p]['p99_stretch_percent']:.1f} %), "
            f"{checks[p]['mean_gap_to_skinned_mm']:.1f} mm from the skinned T-shirt"
        )
        if log:
            log(line)
    return checks


def garment_source(
    model,
    config: DressedConfig,
    people,
    persons: Iterable[int],
    root: str | Path,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> GarmentSource:
    """The garment source of ``config`` for samples of ``persons``: None overrides (skinned garments)
    unless ``config.motion.garment`` is ``"simulated"``, whose T-shirts are simulated first
    (:func:`simulate_tshirts`)."""
    if config.motion is None or config.motion.garment == "skinned":
        return lambda view: None
    who = {int(p): people[int(p)] for p in persons}
    simulate_tshirts(model, config.motion, who, root, progress, log)
    frames = {p: load_garment_frames(root, p) for p in who}

    def source(view: DressedView) -> dict[str, torch.Tensor]:
        return {"tshirt": frames[view.person][view.pose][None].to(model.dtype)}

    return source
