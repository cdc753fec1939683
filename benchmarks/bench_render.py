"""Rendering speed: ``invisible.render`` vs Mitsuba 3's differentiable path tracer, same scene, same run.

Scene: the 26,624-triangle procedural body (``invisible.render.procedural_body``) with a 512 x 512
texture, seen at 512 x 512 (azimuth 20, elevation 10 degrees, 2.4 m, 40 degree field of view).

- ours: ``render`` (moderngl EGL rasteriser, and the pure-PyTorch rasteriser as a second row), Phong
  shading, silhouette antialiasing; forward under ``no_grad``; forward+backward of ``image.mean()``
  to the texture *and* the vertex positions;
- Mitsuba 3 (``llvm_ad_rgb``, needs Debian's ``libllvm19``): the same meshes, texture and camera as a
  diffuse mesh under a constant emitter, ``prb`` integrator (max_depth 2 = direct light), 4 samples
  per pixel; forward ``mi.render``; forward+backward of the image mean to the texture (``prb`` has
  no visibility-aware vertex gradients, so ours does strictly more work there).

Each side runs in its own process with the same thread count (torch ``set_num_threads``, Dr.Jit
``set_thread_count``, llvmpipe ``LP_NUM_THREADS``), and ours also on one thread, the robust setting on
this VM (see ``OURS``); both with
``invisible.runtime.tune_allocator``, worth ~15% CPU to us), in two alternating
rounds; times are medians over both rounds (wall clock, after 3 warm-up runs, which include Mitsuba's
JIT compilation); CPU time (all threads of the process) is shown too, as a busy machine disturbs it
less. Peak memory is the process's peak RSS over warm-up and timing minus its RSS just before
(libraries imported, scene built); Dr.Jit keeps its memory pool between runs. Ratios are Mitsuba
time / our time (wall medians) from this same run.
Run: ``make bench`` or ``python -m benchmarks.bench_render [THREADS]`` (default 2).
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
from pathlib import Path

from benchmarks._common import entry_point, peak_rss_mb, run_worker, set_threads, table

SIZE = 512
SPP = 4
REPEATS = 10
TARGET_FWD_MS, TARGET_FB_MS, TARGET_RATIO = 40.0, 100.0, 3.0


def _rss_mb(key: str = "VmRSS") -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _reset_peak() -> float:
    """Reset this process's peak RSS (VmHWM) to the current RSS; return the current RSS in MB."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass
    return _rss_mb()


def _measure(forward, forward_backward, repeats: int) -> dict:
    """Warm up (3 runs each), then time both; wall and CPU ms lists, and the memory they took."""
    base = _reset_peak()
    for _ in range(3):
        forward()
        forward_backward()
    out = {"rss_mb": base}
    for name, fn in [("fwd", forward), ("fb", forward_backward)]:
        wall, cpu = [], []
        for _ in range(repeats):
            t, c = time.perf_counter(), time.process_time()
            fn()
            wall.append((time.perf_counter() - t) * 1000.0)
            cpu.append((time.process_time() - c) * 1000.0)
        out[f"{name}_ms"], out[f"{name}_cpu_ms"] = wall, cpu
    out["peak_extra_mb"] = peak_rss_mb() - base
    return out


def _scene(dtype_name: str = "float32"):
    import torch

    from invisible.render import orbit_camera, pattern_texture, procedural_body

    body = procedural_body(texture=pattern_texture(512, 512, dtype=getattr(torch, dtype_name)))
    cam = orbit_camera(20.0, 10.0, 2.4, (SIZE, SIZE), fov_deg=40.0, target=(0.0, 0.0, 0.9))
    return body, cam


def _worker_ours(backend: str, threads: int, repeats: int) -> dict:
    set_threads(threads)  # torch threads, 1 interop thread, glibc allocator tuning (invisible.runtime)
    import torch

    from invisible.render import Mesh, RenderSettings, render

    body, cam = _scene()
    settings = RenderSettings(backend=backend)
    verts = body.vertices.clone().requires_grad_()
    tex = body.texture.clone().requires_grad_()

    def forward():
        with torch.no_grad():
            return render(body, cam, settings=settings).image

    def forward_backward():
        mesh = Mesh(verts, body.faces, body.uvs, body.uv_faces, texture=tex)
        render(mesh, cam, settings=settings).image.mean().backward()
        verts.grad = tex.grad = None

    res = _measure(forward, forward_backward, repeats)
    res["coverage"] = float((render(body, cam, settings=settings).alpha > 0).float().mean())
    res["triangles"] = int(body.faces.shape[0])
    return res


def _worker_mitsuba(threads: int, repeats: int) -> dict:
    set_threads(threads)  # the same process settings as ours (the allocator tuning included)
    import drjit as dr
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    dr.set_thread_count(threads)
    from invisible.render.mitsuba_scene import mitsuba_scene

    body, cam = _scene()
    scene = mitsuba_scene(body, cam, spp=SPP, integrator="prb", max_depth=2)
    params = mi.traverse(scene)
    key = "mesh0.bsdf.reflectance.data"
    seed = [0]

    def forward():
        seed[0] += 1
        img = mi.render(scene, spp=SPP, seed=seed[0])
        dr.eval(img)
        dr.sync_thread()  # the LLVM backend runs kernels asynchronously
        return img

    def forward_backward():
        seed[0] += 1
        dr.enable_grad(params[key])
        params.update()
        img = mi.render(scene, params, spp=SPP, seed=seed[0])
        loss = dr.mean(img, axis=None)
        dr.backward(loss)
        g = dr.grad(params[key])
        dr.eval(g)
        dr.sync_thread()
        dr.disable_grad(params[key])
        params.update()

    return _measure(forward, forward_backward, repeats)


def worker(args: list[str]) -> None:
    kind, threads, repeats = args[0], int(args[1]), int(args[2])
    if kind == "mitsuba":
        res = _worker_mitsuba(threads, repeats)
    else:
        res = _worker_ours(kind, threads, repeats)
    print(json.dumps(res))


# Our thread settings, each run in its own worker process (libgomp reads its variables at start-up).
# On this 2-core VM a sleeping vCPU is slow to wake, and most of the renderer's ops are too small to
# split well: with 2 torch threads under OMP_WAIT_POLICY=PASSIVE every parallel op pays that wake-up
# (measured ~2x slower forward on an idle machine than 1 thread); a short spin (GOMP_SPINCOUNT) avoids
# it on an idle machine but steals the core from a neighbour on a busy one (measured 5x slower). One
# torch thread and one llvmpipe thread is the robust setting: nothing to wake, nothing spinning.
# Dr.Jit (Mitsuba) runs its own pool with ``threads`` threads.
OURS = {
    "one": ("1 torch + 1 llvmpipe thread", 1, {"OMP_WAIT_POLICY": "PASSIVE"}),
    "passive": ("{t} threads, OMP_WAIT_POLICY=PASSIVE", None, {"OMP_WAIT_POLICY": "PASSIVE"}),
    "spin": ("{t} threads, GOMP_SPINCOUNT=30000", None, {"GOMP_SPINCOUNT": "30000"}),
}


def _run(kind: str, threads: int, repeats: int, env_extra: dict[str, str]) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    env.update(env_extra)
    env["LP_NUM_THREADS"] = str(threads)
    return run_worker("benchmarks.bench_render", kind, str(threads), str(repeats), env=env)


def main(threads: int = 2, rounds: int = 2, repeats: int = REPEATS) -> dict:
    """Print medians, ratios and memory; return them (ms, MB)."""
    order = [*OURS, "mitsuba"]
    runs: dict[str, list[dict]] = {k: [] for k in (*OURS, "torch", "mitsuba")}
    for r in range(rounds):
        for kind in order if r % 2 == 0 else order[::-1]:
            if kind == "mitsuba":
                runs[kind].append(_run("mitsuba", threads, repeats, {"OMP_WAIT_POLICY": "PASSIVE"}))
            else:
                _, t, env_extra = OURS[kind]
                runs[kind].append(_run("moderngl", t or threads, repeats, env_extra))
    short = max(3, repeats // 2)
    runs["torch"].append(_run("torch", 1, short, OURS["one"][2]))

    def pooled(v: list[dict], key: str) -> float:
        return statistics.median([t for run in v for t in run[key]])

    med = {
        k: {
            "fwd": pooled(v, "fwd_ms"),
            "fb": pooled(v, "fb_ms"),
            "fwd_cpu": pooled(v, "fwd_cpu_ms"),
            "fb_cpu": pooled(v, "fb_cpu_ms"),
            "mem": max(run["peak_extra_mb"] for run in v),
            "rss": max(run["rss_mb"] for run in v),
        }
        for k, v in runs.items()
    }
    tri = runs["one"][0]["triangles"]
    cov = runs["one"][0]["coverage"]
    print(
        f"render {SIZE}x{SIZE}, {tri:,} triangles ({cov:.0%} of the pixels covered), 512x512 texture; "
        f"Mitsuba: {threads} Dr.Jit threads; "
        f"medians of {rounds} rounds x {repeats} runs; load average {os.getloadavg()[0]:.1f} at the end"
    )
    mi_ = med["mitsuba"]
    rows = [
        [
            "",
            "forward ms",
            "fwd+bwd ms",
            "CPU fwd / fwd+bwd ms",
            "peak extra MB",
            "RSS before MB",
            "fwd ratio",
            "fwd+bwd ratio",
        ]
    ]
    for name, k in [
        *((f"ours (moderngl), {label.format(t=threads)}", k) for k, (label, _, _) in OURS.items()),
        ("ours (PyTorch raster), 1 torch thread", "torch"),
        (f"Mitsuba 3 prb llvm_ad_rgb {SPP} spp", "mitsuba"),
    ]:
        m = med[k]
        rows.append(
            [
                name,
                f"{m['fwd']:.1f}",
                f"{m['fb']:.1f}",
                f"{m['fwd_cpu']:.0f} / {m['fb_cpu']:.0f}",
                f"{m['mem']:.0f}",
                f"{m['rss']:.0f}",
                f"{mi_['fwd'] / m['fwd']:.1f}x",
                f"{mi_['fb'] / m['fb']:.1f}x",
            ]
        )
    print(table(rows))
    ours = med["one"]

    def verdict(ok: bool) -> str:
        return "met" if ok else "missed"

    print(
        f"targets: forward <= {TARGET_FWD_MS:.0f} ms ({verdict(ours['fwd'] <= TARGET_FWD_MS)}), "
        f"fwd+bwd <= {TARGET_FB_MS:.0f} ms ({verdict(ours['fb'] <= TARGET_FB_MS)}), "
        f">= {TARGET_RATIO:.0f}x faster than Mitsuba's differentiable render "
        f"({verdict(mi_['fb'] / ours['fb'] >= TARGET_RATIO)}: "
        f"{mi_['fb'] / ours['fb']:.1f}x fwd+bwd, {mi_['fwd'] / ours['fwd']:.1f}x forward)"
    )
    print(
        f"CPU-time ratios (less disturbed by a busy machine): {mi_['fb_cpu'] / ours['fb_cpu']:.1f}x fwd+bwd, "
        f"{mi_['fwd_cpu'] / ours['fwd_cpu']:.1f}x forward"
    )
    print(f"targets are read on the first row (ours on one core; Mitsuba on {threads})")
    return med


if __name__ == "__main__":
    entry_point(worker, lambda threads: main(threads if len(sys.argv) > 1 else 2))
