"""Benchmark of the expert-data analysis (not a test): time, peak memory, speed-up over scipy.

    ILPO_DATA_DIR=/tmp/ilpo-data python bench/bench_analysis.py [--env CartPole-v1] [--repeats 3]

1. The whole analysis (``run_analysis``: Ward dendrogram, selection sweep k=2..20, Table 1,
   figure data, files) on all transitions. Target: <= 60 s, peak RSS <= 2 GiB.
2. Ward clustering of all transitions and the cuts at every k=2..20. Target: <= 30 s, <= 1 GiB.
3. One transitions-vs-actions disparity at n=2,000: scipy.spatial.procrustes on the dense
   matrices vs the exact low-rank path (from the raw transitions). Target: >= 100x.

Each measured part of 1 and 2 runs in a fresh subprocess, which reports its own peak RSS
(ru_maxrss, imports included). Times are medians over ``--repeats`` runs; the machine may be
busy, so the spread is printed too.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _rss_mib() -> float:
    """Peak resident memory of this process in MiB.

    VmHWM, not ru_maxrss: Linux carries ru_maxrss across fork + exec, so a child would report
    the parent's peak (which holds torch and the dataset) instead of its own.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def child(kind: str, path: str) -> None:
    """Runs one measured part and prints a JSON line (wall time, peak RSS)."""
    import numpy as np

    from ilpo.data.datasets import load_dataset
    from ilpo.diagnostics.selection import AnalysisConfig, run_analysis
    from ilpo.priors import Dendrogram

    base = _rss_mib()
    out: dict = {}
    if kind == "analysis":
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            result = run_analysis(path, Path(tmp) / "out", AnalysisConfig())
            out["wall"] = time.perf_counter() - t0
        out.update(
            timings=result["timings_s"],
            table1=result["table1"],
            chosen_k=result["selection"]["chosen_k"],
            clusterable=result["clusterability"]["clusterable"],
        )
    elif kind == "clustering":
        deltas = load_dataset(path).transitions.deltas
        base = _rss_mib()
        t0 = time.perf_counter()
        labels = Dendrogram(deltas).cuts(range(2, 21))
        out["wall"] = time.perf_counter() - t0
        out["sizes_k20"] = np.bincount(labels[20]).tolist()
    else:
        raise SystemExit(f"unknown child {kind}")
    out.update(base_rss_mib=base, peak_rss_mib=_rss_mib())
    print(json.dumps(out))


def run_child(kind: str, path: Path) -> dict:
    path_var = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path_var)
    proc = subprocess.run(
        [sys.executable, __file__, "--child", kind, str(path)],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    if proc.returncode != 0:
        raise SystemExit(f"child {kind} failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def verdict(ok: bool) -> str:
    return "OK" if ok else "MISSED"


def spread(values: list[float]) -> str:
    return ", ".join(f"{v:.2f}" for v in values)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--expert", default="deterministic", choices=["deterministic", "noisy"])
    parser.add_argument("--size", type=int, default=50_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--ratio-n", type=int, default=2000)
    parser.add_argument("--child", nargs=2, metavar=("KIND", "PATH"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return 0

    from scipy.spatial import procrustes
    from threadpoolctl import threadpool_limits

    from ilpo.config import DatasetConfig
    from ilpo.data.datasets import data_dir, get_dataset
    from ilpo.diagnostics.procrustes import (
        distance_label_disparity,
        distance_matrix,
        inequality_matrix,
    )

    t0 = time.perf_counter()
    dataset, path, recorded = get_dataset(
        DatasetConfig(env=args.env, expert=args.expert, size=args.size, seed=args.seed)
    )
    n = len(dataset)
    print(f"ILPO analysis benchmark: {args.env} {args.expert}, {n} transitions, obs "
          f"{dataset.transitions.obs_shape}, seed {args.seed}")  # fmt: skip
    print(f"  dataset {path} ({'recorded' if recorded else 'cached'} in "
          f"{time.perf_counter() - t0:.1f} s; ILPO_DATA_DIR={data_dir()})")  # fmt: skip
    print(f"  machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} "
          f"(other jobs make timings noisy), python {sys.version.split()[0]}")  # fmt: skip

    # 1. the whole analysis
    runs = [run_child("analysis", path) for _ in range(args.repeats)]
    walls = [r["wall"] for r in runs]
    peak = max(r["peak_rss_mib"] for r in runs)
    wall = statistics.median(walls)
    last = runs[-1]
    print(f"\n[1] run_analysis: selection sweep k=2..20 + Table 1 + figures on all {n} transitions")
    print(f"    wall  median {wall:.1f} s  (runs: {spread(walls)})  target <= 60 s: "
          f"{verdict(wall <= 60)}")  # fmt: skip
    base = runs[0]["base_rss_mib"]
    print(f"    peak RSS {peak:.0f} MiB  (interpreter + imports: {base:.0f} MiB)  "
          f"target <= 2048 MiB: {verdict(peak <= 2048)}")  # fmt: skip
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in last["timings"].items())
    print(f"    stages (last run): {stages}")
    t1 = last["table1"]
    if t1:
        print(f"    Table 1: state-action {t1['state_action']:.4f}, "
              f"transition-action {t1['transition_action']:.4f}")  # fmt: skip
    print(f"    chosen k = {last['chosen_k']}, clusterable = {last['clusterable']}")

    # 2. clustering alone
    runs = [run_child("clustering", path) for _ in range(args.repeats)]
    walls = [r["wall"] for r in runs]
    peak = max(r["peak_rss_mib"] for r in runs)
    wall = statistics.median(walls)
    print(f"\n[2] Ward dendrogram of {n} transitions + cuts at every k=2..20")
    print(f"    wall  median {wall:.1f} s  (runs: {spread(walls)})  target <= 30 s: "
          f"{verdict(wall <= 30)}")  # fmt: skip
    print(f"    peak RSS {peak:.0f} MiB  (before clustering: {runs[0]['base_rss_mib']:.0f} MiB)  "
          f"target <= 1024 MiB: {verdict(peak <= 1024)}")  # fmt: skip
    print(f"    cluster sizes at k=20: {runs[-1]['sizes_k20']}")

    # 3. speed-up over scipy at n = ratio_n
    m = min(args.ratio_n, n)
    deltas = dataset.transitions.deltas[:m]
    actions = dataset.ground_truth_actions()[:m]
    t = time.perf_counter()
    dense_a, dense_b = distance_matrix(deltas), inequality_matrix(actions)
    build = time.perf_counter() - t
    scipy_times, fast_times = [], []
    for _ in range(args.repeats):
        # One BLAS thread: on this busy 2-core machine scipy's SVD is 2-3x slower with two.
        with threadpool_limits(limits=1, user_api="blas"):
            t = time.perf_counter()
            ref = float(procrustes(dense_a, dense_b)[2])
            scipy_times.append(time.perf_counter() - t)
        t = time.perf_counter()
        fast = distance_label_disparity(deltas, actions)
        fast_times.append(time.perf_counter() - t)
    st, ft = statistics.median(scipy_times), statistics.median(fast_times)
    ratio = st / ft
    print(f"\n[3] transitions-vs-actions disparity at n={m}")
    print(f"    scipy.spatial.procrustes (dense {m}x{m}, 1 BLAS thread): median {st:.2f} s "
          f"(runs: {spread(scipy_times)})")  # fmt: skip
    print(f"    (building the two dense matrices took {build:.2f} s more, not counted)")
    print(f"    exact low-rank path (from the raw transitions): median {ft * 1e3:.1f} ms "
          f"(runs: {', '.join(f'{v * 1e3:.1f}' for v in fast_times)} ms)")  # fmt: skip
    print(f"    ratio {ratio:.0f}x  target >= 100x: {verdict(ratio >= 100)}")
    print(f"    disparity scipy {ref:.15f}, ours {fast:.15f}, |difference| {abs(ref - fast):.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
