"""Benchmark of ``ilpo analyze`` against another checkout (not a test): times and equal results.

    git worktree add /tmp/analyze-base main        # today's code, once
    ILPO_DATA_DIR=/tmp/ilpo-data python bench/bench_analyze.py --env LunarLander-v3 \\
        [--base /tmp/analyze-base] [--repeats 3]

Records (or reuses) the dataset, then runs ``run_analysis`` (Table 1, the k = 2..20 curves,
every criterion, the figures, the files) on it with the base checkout's code and with this
one, alternately, each in a fresh subprocess whose PYTHONPATH is its checkout, on one thread
(OMP/OPENBLAS/MKL_NUM_THREADS=1, ``workers=1``). Per run: wall and CPU seconds of the call
(user + sys of the process while it ran; the process does nothing else), the load average,
and the CPU seconds of each part of ``timings_s`` (the child times them with
``time.process_time``). Then the medians, their ratio, and whether the two ``analysis.json``
are equal: every string, integer and boolean the same, every float within ``--tol`` (relative
to max(1, |value|)), the timings and the dataset path aside.
Target of issue 27: at most 10 s on an idle core. The machine may be busy: CPU seconds say
more than wall seconds then, and both runs share the same load.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("dendrogram", "transitions_pass", "states_pass", "criteria", "figures")
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def child(root: str, dataset: str, out: str) -> None:
    """Runs one analysis with the code of ``root`` and prints a JSON line of its times."""
    sys.path.insert(0, root)
    import types

    import ilpo
    from ilpo.diagnostics import selection

    if not Path(ilpo.__file__).resolve().is_relative_to(Path(root).resolve()):
        raise SystemExit(f"imported {ilpo.__file__}, not the checkout {root}")
    # The parts of timings_s in CPU seconds: the module reads its clock as time.perf_counter.
    selection.time = types.SimpleNamespace(perf_counter=time.process_time)  # type: ignore[assignment]
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    result = selection.run_analysis(dataset, out, selection.AnalysisConfig(workers=1))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(json.dumps({"wall": wall, "cpu": cpu, "load": load, "parts": result["timings_s"]}))


def run_child(root: Path, dataset: Path, out: Path) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=str(root), **ONE_THREAD)
    proc = subprocess.run(
        [sys.executable, __file__, "--child", str(root), str(dataset), str(out)],
        capture_output=True, text=True, env=env, check=False, cwd=root,
    )  # fmt: skip
    if proc.returncode != 0:
        raise SystemExit(f"analysis with {root} failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def compare(a: Any, b: Any, tol: float, path: str = "") -> tuple[list[str], float, str, int]:
    """(differences, largest float difference, where, floats compared) of two JSON trees."""
    diffs: list[str] = []
    pairs: list[tuple[Any, Any, str]] = []  # the children to compare, when a and b have any
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            sub = f"{path}.{key}" if path else key
            if sub in ("timings_s", "dataset.path"):
                continue
            if key not in a or key not in b:
                diffs.append(f"{sub}: only in one")
            else:
                pairs.append((a[key], b[key], sub))
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: lengths {len(a)} and {len(b)}"], 0.0, "", 0
        pairs = [(x, y, f"{path}[{i}]") for i, (x, y) in enumerate(zip(a, b, strict=True))]
    else:
        return _compare_leaf(a, b, tol, path)
    worst, where, count = 0.0, "", 0
    for x, y, sub in pairs:
        d, w, at, c = compare(x, y, tol, sub)
        diffs += d
        count += c
        if w > worst:
            worst, where = w, at
    return diffs, worst, where, count


def _compare_leaf(a: Any, b: Any, tol: float, path: str) -> tuple[list[str], float, str, int]:
    if isinstance(a, float) or isinstance(b, float):
        if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
            return ([] if a == b else [f"{path}: {a!r} vs {b!r}"]), 0.0, "", 0
        diff = abs(float(a) - float(b)) / max(1.0, abs(float(a)), abs(float(b)))
        return ([] if diff <= tol else [f"{path}: {a!r} vs {b!r}"]), diff, path, 1
    return ([] if a == b and type(a) is type(b) else [f"{path}: {a!r} vs {b!r}"]), 0.0, "", 0


def describe(root: Path) -> str:
    head = subprocess.run(
        ["git", "-C", str(root), "log", "-1", "--format=%h %s"],
        capture_output=True, text=True, check=False,
    ).stdout.strip()  # fmt: skip
    dirty = subprocess.run(
        ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
        capture_output=True, text=True, check=False,
    ).stdout.strip()  # fmt: skip
    return f"{root} ({head[:60]}{', modified' if dirty else ''})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="LunarLander-v3")
    parser.add_argument("--expert", default="deterministic", choices=["deterministic", "noisy"])
    parser.add_argument("--size", type=int, default=50_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--base", type=Path, default=Path("/tmp/analyze-base"))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--tol", type=float, default=1e-12)
    parser.add_argument(
        "--child", nargs=3, metavar=("ROOT", "DATASET", "OUT"), help=argparse.SUPPRESS
    )
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return 0
    if not (args.base / "ilpo").is_dir():
        raise SystemExit(f"no checkout at {args.base}: git worktree add {args.base} main")

    sys.path.insert(0, str(ROOT))
    from ilpo.config import DatasetConfig
    from ilpo.data.datasets import data_dir, get_dataset

    t0 = time.perf_counter()
    dataset, path, recorded = get_dataset(
        DatasetConfig(env=args.env, expert=args.expert, size=args.size, seed=args.seed)
    )
    print(f"ilpo analyze: {args.env} {args.expert}, {len(dataset)} transitions, obs "
          f"{dataset.transitions.obs_shape}, seed {args.seed}")  # fmt: skip
    print(f"  dataset {path} ({'recorded' if recorded else 'cached'} in "
          f"{time.perf_counter() - t0:.1f} s; ILPO_DATA_DIR={data_dir()})")  # fmt: skip
    impls = {"base": args.base.resolve(), "this": ROOT}
    for name, root in impls.items():
        print(f"  {name}: {describe(root)}")
    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    threads = ", ".join(f"{k}=1" for k in ONE_THREAD)
    print(f"  one thread each ({threads}, workers=1); {os.cpu_count()} CPUs, load average {load}")

    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in impls}
    header = f"  {'run':>3} {'code':<4} {'wall s':>7} {'cpu s':>6} {'load':>5}  " + " ".join(
        f"{p[:11]:>11}" for p in PARTS
    )
    print(f"\n{header}   (parts: CPU s)")
    with tempfile.TemporaryDirectory(prefix="bench-analyze-") as tmp:
        for rep in range(args.repeats):
            for name, root in impls.items():
                out = Path(tmp) / f"{name}-{rep}"
                r = run_child(root, path, out)
                r["result"] = json.loads((out / "analysis.json").read_text())
                runs[name].append(r)
                parts = " ".join(f"{r['parts'].get(p, 0.0):11.2f}" for p in PARTS)
                print(f"  {rep + 1:>3} {name:<4} {r['wall']:7.2f} {r['cpu']:6.2f} "
                      f"{r['load']:5.1f}  {parts}", flush=True)  # fmt: skip

    med = {name: {key: statistics.median(r[key] for r in rs) for key in ("wall", "cpu")}
           for name, rs in runs.items()}  # fmt: skip
    b, t = med["base"], med["this"]
    print(f"\n  median wall: base {b['wall']:.2f} s, this {t['wall']:.2f} s, "
          f"ratio {b['wall'] / t['wall']:.1f}x")  # fmt: skip
    print(f"  median CPU:  base {b['cpu']:.2f} s, this {t['cpu']:.2f} s, "
          f"ratio {b['cpu'] / t['cpu']:.1f}x   (target: <= 10 s on an idle core)")  # fmt: skip
    print(f"  load average now {' '.join(f'{v:.2f}' for v in os.getloadavg())}")

    ref = runs["base"][0]["result"]
    ok = True
    for name, rs in runs.items():
        for i, r in enumerate(rs):
            diffs, worst, where, count = compare(ref, r["result"], args.tol)
            if diffs:
                ok = False
                print(f"  results of {name} run {i + 1} DIFFER from base run 1 ({len(diffs)}):")
                for line in diffs[:10]:
                    print(f"    {line}")
            elif name == "this" and i == 0:
                print(f"  results equal: {count} floats within {args.tol:g} (largest relative "
                      f"difference {worst:.1e}{f' at {where}' if where else ''}), every "
                      "other field identical")  # fmt: skip
    sel, t1 = ref["selection"], ref["table1"]
    if t1:
        print(f"  Table 1: state-action {t1['state_action']:.6f}, "
              f"transition-action {t1['transition_action']:.6f}")  # fmt: skip
    curve = ", ".join(f"{v:.4f}" for v in sel["transitions_vs_clusters"])
    print(f"  transitions-vs-clusters k=2..20: {curve}")
    print(
        f"  chosen k = {sel['chosen_k']} ({sel['criterion_name']}); criteria: "
        + ", ".join(f"{n} {c['k']}" for n, c in ref["criteria"].items())
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
