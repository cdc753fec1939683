"""Pose network speed: the PyTorch port vs the original TensorFlow graph, same machine, same run.

Forward and forward+backward (gradient w.r.t. the input, weights frozen) at 368x432, batch 1 and 8.
``forward`` is the default path: the third no-grad call at a shape compiles it with oneDNN Graph
(``TFGraphNet.fuse``, a warm-up call here, like TensorFlow's first ``Session.run``); ``forward_eager``
is the same network with ``fuse = False`` (the per-op oneDNN kernels). Timing: both frameworks in one
process, alternating call by call, so machine noise hits both alike; medians of wall time and of
process CPU time (the steadier figure on a busy machine). Peak memory: each framework alone in its own
process. Run in the reference venv: ``make bench`` or
``.venv-tf/bin/python -m benchmarks.bench_model [THREADS]``.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time

from benchmarks._common import peak_rss_mb, run_worker, set_threads, table

H, W = 368, 432
PASSES = ("forward", "forward_eager", "forward_backward")
WARMUP = 3  # untimed calls per pass and framework (the third no-grad call compiles the torch forward)


def _torch_fns(batch: int):
    import torch

    from invisible.models import load_model

    model = load_model("mobilenet_thin")
    eager = load_model("mobilenet_thin")
    eager.graph.fuse = False
    x = torch.rand(batch, 3, H, W, generator=torch.Generator().manual_seed(0)) * 255

    def fwd():
        with torch.no_grad():
            model(x)

    def fwd_eager():
        with torch.no_grad():
            eager(x)

    def fwd_bwd():
        xi = x.clone().requires_grad_(True)
        model(xi).concat().sum().backward()

    return {"forward": fwd, "forward_eager": fwd_eager, "forward_backward": fwd_bwd}


def _tf_fns(batch: int, threads: int):
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
    import numpy as np
    import tensorflow as tf

    from invisible.models import default_graph_path

    gd = tf.compat.v1.GraphDef()
    gd.ParseFromString(default_graph_path().read_bytes())
    graph = tf.Graph()
    with graph.as_default():
        tf.compat.v1.import_graph_def(gd, name="")
        inp = graph.get_tensor_by_name("image:0")
        out = graph.get_tensor_by_name("Openpose/concat_stage7:0")
        grad = tf.compat.v1.gradients(tf.reduce_sum(out), inp)[0]
    cfg = tf.compat.v1.ConfigProto(intra_op_parallelism_threads=threads, inter_op_parallelism_threads=1)
    sess = tf.compat.v1.Session(graph=graph, config=cfg)
    x = (np.random.default_rng(0).random((batch, H, W, 3)) * 255).astype(np.float32)
    def fwd():
        return sess.run(out, {inp: x})

    return {"forward": fwd, "forward_eager": fwd, "forward_backward": lambda: sess.run(grad, {inp: x})}


def _timed(fn) -> tuple[float, float]:
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


# Timed calls per framework and pass after the warm-up; the forward passes of both torch paths and TF are
# interleaved call by call in one loop (so all three see the same machine), forward+backward in another.
REPS = {1: 25, 8: 5}
GROUPS = (("forward", "forward_eager"), ("forward_backward",))


def worker(argv: list[str]) -> None:
    mode, batch, threads = argv[0], int(argv[1]), int(argv[2])
    set_threads(threads)
    if mode == "both":  # alternate torch and TF call by call
        fns = {"torch": _torch_fns(batch), "tf": _tf_fns(batch, threads)}
        res: dict = {}
        for group in GROUPS:
            calls = [("torch", key) for key in group] + [("tf", group[0])]
            samples: dict = {c: [] for c in calls}
            for i in range(REPS[batch] + WARMUP):
                for fw, key in calls:
                    t = _timed(fns[fw][key])
                    if i >= WARMUP:
                        samples[(fw, key)].append(t)
            for key in group:
                for fw, k in (("torch", key), ("tf", group[0])):
                    res[f"{fw}_{key}_wall"] = statistics.median(v[0] for v in samples[(fw, k)])
                    res[f"{fw}_{key}_cpu"] = statistics.median(v[1] for v in samples[(fw, k)])
    else:  # peak memory of one framework alone, forward+backward
        fns = _torch_fns(batch) if mode == "torch" else _tf_fns(batch, threads)
        for _ in range(2):
            fns["forward_backward"]()
        res = {"peak_mb": peak_rss_mb()}
    print(json.dumps(res))


def main(threads: int = 1) -> dict:
    rows = [["batch", "pass", "torch wall ms", "TF wall ms", "wall ratio", "torch CPU ms", "TF CPU ms",
             "CPU ratio"]]
    results: dict = {}
    for batch in (1, 8):
        r = run_worker("benchmarks.bench_model", "both", str(batch), str(threads))
        for key in PASSES:
            tw, fw = r[f"torch_{key}_wall"], r[f"tf_{key}_wall"]
            tc, fc = r[f"torch_{key}_cpu"], r[f"tf_{key}_cpu"]
            results[f"b{batch}_{key}_wall_ratio"] = tw / fw
            results[f"b{batch}_{key}_cpu_ratio"] = tc / fc
            rows.append([str(batch), key, f"{tw * 1e3:.0f}", f"{fw * 1e3:.0f}", f"{tw / fw:.2f}x",
                         f"{tc * 1e3:.0f}", f"{fc * 1e3:.0f}", f"{tc / fc:.2f}x"])
    mem = {fw: run_worker("benchmarks.bench_model", fw, "8", str(threads))["peak_mb"]
           for fw in ("torch", "tf")}
    results.update({f"{fw}_b8_fwd_bwd_peak_mb": v for fw, v in mem.items()})
    print(f"mobilenet_thin at {H}x{W}: PyTorch port vs TensorFlow graph; {threads} thread(s), "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}; medians, alternating calls")
    print(table(rows))
    print(f"peak RSS, batch 8 forward+backward: torch {mem['torch']:.0f} MB, TF {mem['tf']:.0f} MB "
          f"(ratio {mem['torch'] / mem['tf']:.2f}x)")
    print("target: forward wall ratio <= 1.0x")
    return results


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        worker(sys.argv[2:])
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 1)
