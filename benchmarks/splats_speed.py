"""Splat rasterizer speed: Numba forward vs the plain vectorised PyTorch rasterizer, one run.

    /work/venv/bin/python benchmarks/splats_speed.py            # the issue's table
    /work/venv/bin/python benchmarks/splats_speed.py --quick    # small sizes, a smoke run
    /work/venv/bin/python benchmarks/splats_speed.py --full     # also the dense baseline at 512^2/100k and 1M

Prints a markdown table and writes benchmarks/results/splats_speed.json. Every number in one
table comes from the same process, so ratios hold even on a shared, noisy machine. The scene:
N random anisotropic Gaussians (log-uniform scales 1-5 cm, random rotations, opacity 0.2-1)
filling a 3.2 x 3.2 x 2 m box 3-5 m in front of a 50 degree camera.

Targets (issue 3): Numba >= 20x the plain PyTorch rasterizer at 256^2 with 100k Gaussians, and
512^2 with 100k Gaussians under 1 s per frame on the 2-core machine.
"""

from __future__ import annotations

import os

# Torch's and Numba's OpenMP pools spin-wait between parallel regions; on a shared machine that
# costs several x on small-tensor work. Must be set before either runtime starts.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from solvers.splats.raster_numba import rasterize  # noqa: E402
from solvers.splats.raster_torch import rasterize_dense_torch, rasterize_torch  # noqa: E402


def scene(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    m = rng.uniform(-1, 1, (n, 3)) * [1.6, 1.6, 1.0]
    m[:, 2] += 4.0
    s = np.exp(rng.uniform(np.log(0.01), np.log(0.05), (n, 3)))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return m, s, q, rng.uniform(0.2, 1.0, n), rng.uniform(0, 1, (n, 3))


def camera(res: int):
    f = 0.5 * res / np.tan(np.radians(25.0))
    return np.eye(4), np.array([f, f, (res - 1) / 2, (res - 1) / 2])


def timed(fn, repeats: int) -> tuple[float, object]:
    out, ts = None, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def forward_section(args, sizes, resolutions):
    """Numba against the plain torch rasterizer.

    The plain one evaluates every Gaussian at every pixel (chunks of 256, nothing to skip), so its
    time is linear in N x H x W. It runs in full at two anchors, (N0, res/2) and (N0, res) with
    N0 = the smallest N, which checks that scaling; the other cases are scaled from the larger
    anchor by N x H x W. ``--full`` runs every case in full instead.
    """
    torch.set_grad_enabled(False)
    n0, r0 = sizes[0], resolutions[0]
    anchors = [(n0, r0 // 2), (n0, r0)]
    warm_sub = [torch.tensor(a, dtype=torch.float32) for a in scene(256, seed=6)]
    rasterize_dense_torch(*warm_sub, *camera(64), 64, 64)  # warm-up of torch's kernels
    rasterize(*scene(1000), *camera(64), 64, 64)  # JIT (or cache load) outside the timings
    rows, anchor_s = [], None
    for n, res in anchors + [
        (n, res) for n in sizes for res in resolutions if (n, res) not in anchors
    ]:
        sc = scene(n)
        V, K = camera(res)
        reps = args.repeats if n < 1_000_000 else 1
        rasterize(*sc, V, K, res, res)
        t_nb, out = timed(lambda: rasterize(*sc, V, K, res, res), reps)  # noqa: B023
        row = {"N": n, "res": res, "numba_s": t_nb, "numba_fps": 1 / t_nb, "visible": out[3]}
        if args.full or (n, res) in anchors:
            ts = [torch.tensor(a, dtype=torch.float32) for a in sc]
            t_d, dense = timed(lambda: rasterize_dense_torch(*ts, V, K, res, res), 1)  # noqa: B023
            row.update(torch_dense_s=t_d, dense_measured=True)
            row["max_abs_diff_f32"] = float(np.abs(dense[0].numpy() - out[0]).max())
            if (n, res) == anchors[1]:
                anchor_s = t_d
        else:
            scale = (n / n0) * (res / r0) ** 2
            row.update(torch_dense_s=anchor_s * scale, dense_measured=False)
        row["speedup"] = row["torch_dense_s"] / t_nb
        rows.append(row)
        print(row, flush=True)
    return rows


def grad_section(args):
    # differentiable: forward + backward at 128^2 with 20k Gaussians (float32 and float64)
    grad_rows = []
    n, res = (20_000, 128) if not args.quick else (2_000, 64)
    sc = scene(n, seed=1)
    V, K = camera(res)
    torch.set_grad_enabled(True)
    warm = [torch.tensor(a) for a in scene(200, seed=2)]
    for ck in (False, True):  # JIT / cache load and checkpoint set-up outside the timings
        w = [t.requires_grad_() for t in warm]
        rasterize_torch(*w, V, K, res, res, checkpoint=ck)[0].sum().backward()
    for dt in (torch.float32, torch.float64):
        for ck in (False, True):
            ts = [torch.tensor(a, dtype=dt, requires_grad=True) for a in sc]
            rss0 = maxrss_mb()

            def fwd_bwd(ts=ts, ck=ck):
                rgb, alpha, depth = rasterize_torch(*ts, V, K, res, res, checkpoint=ck)
                (rgb.sum() + alpha.sum()).backward()
                return rgb

            st = {}
            t0 = time.perf_counter()
            rasterize_torch(*[t.detach() for t in ts], V, K, res, res, stats=st)
            t_f = time.perf_counter() - t0
            t_fb, _ = timed(fwd_bwd, 1)
            grad_rows.append({
                "N": n, "res": res, "dtype": str(dt).split(".")[-1], "checkpoint": ck,
                "forward_s": t_f, "forward_backward_s": t_fb,
                "max_tile_elements": st["max_tile_elements"], "NxHxW": n * res * res,
                "maxrss_growth_mb": maxrss_mb() - rss0,
            })  # fmt: skip
            print(grad_rows[-1], flush=True)
    ts = [torch.tensor(a, dtype=torch.float32) for a in sc]
    with torch.no_grad():
        t_dense_f, _ = timed(lambda: rasterize_dense_torch(*ts, V, K, res, res), 1)

    return grad_rows, t_dense_f, n, res


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true", help="small sizes (smoke test)")
    ap.add_argument("--full", action="store_true", help="dense baseline for every case (slow)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--grad-only", action="store_true", help="only the differentiable rasterizer")
    args = ap.parse_args()
    sizes = [10_000, 100_000, 1_000_000] if not args.quick else [2_000, 10_000]
    resolutions = [256, 512] if not args.quick else [64, 128]
    rows = []
    grad_rows, t_dense_f, n, res = grad_section(args)
    if not args.grad_only:
        rows = forward_section(args, sizes, resolutions)
    print("\n### Numba forward vs plain vectorised PyTorch (same math), one process\n")
    print(
        "| N | image | Numba s/frame | Numba frames/s | plain torch s/frame | speed-up | max abs diff (f32 torch) |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        dense = f"{r['torch_dense_s']:.2f}" + ("" if r["dense_measured"] else " (scaled)")
        diff = f"{r['max_abs_diff_f32']:.1e}" if "max_abs_diff_f32" in r else "-"
        print(
            f"| {r['N']:,} | {r['res']}^2 | {r['numba_s']:.3f} | {r['numba_fps']:.2f} | {dense} | "
            f"{r['speedup']:.0f}x | {diff} |"
        )
    anchors = [r for r in rows if r["dense_measured"]]
    if len(anchors) >= 2:
        a, b = anchors[0], anchors[1]
        print(
            f"\nplain torch scaling check: {b['res']}^2 / {a['res']}^2 = "
            f"{b['torch_dense_s'] / a['torch_dense_s']:.2f} (pixel ratio {(b['res'] / a['res']) ** 2:.0f})"
        )
    print(
        "(scaled) = the measured plain-torch time at the largest measured anchor x (N x H x W) ratio "
        "(its cost is linear in N x H x W); --full times every case."
    )
    print("\n### Differentiable tiled torch rasterizer, forward + backward\n")
    print(
        "| N | image | dtype | checkpoint | forward s | forward+backward s | largest block | N x H x W | max RSS growth MB |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in grad_rows:
        print(f"| {r['N']:,} | {r['res']}^2 | {r['dtype']} | {r['checkpoint']} | {r['forward_s']:.2f} | "
              f"{r['forward_backward_s']:.2f} | {r['max_tile_elements']:,} | {r['NxHxW']:,} | {r['maxrss_growth_mb']:.0f} |")  # fmt: skip
    print(
        f"\nplain torch forward only at {res}^2 with {n:,}: {t_dense_f:.2f} s "
        "(its backward would keep N x H x W intermediates, so it is not run)"
    )
    out = Path(__file__).resolve().parent / "results"
    out.mkdir(exist_ok=True)
    info = {"threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
            "load_avg": os.getloadavg(), "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY")}  # fmt: skip
    (out / "splats_speed.json").write_text(
        json.dumps({"forward": rows, "grad": grad_rows, "info": info}, indent=1)
    )
    print(f"\nload average during the run: {info['load_avg']}")


if __name__ == "__main__":
    main()
