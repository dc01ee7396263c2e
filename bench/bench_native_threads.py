"""The batched ARN update at 1 and more threads: ``ilpo.native``'s loop (split over seeds)
against torch's batched products.

300 MountainCar ARNs (12 policies x 25 remaps), a replay batch of 32 each: the time of one
``ArnStack.loss_and_grads`` (forward, cross-entropy, backward) through ``ilpo.native``'s loop
(with T torch threads the ARNs are split into T spans, one thread each: ``ilpo.native.ops``)
and through torch's products at T threads, alternating, median of ``--repeats``. Prints each
time, the loop's speed-up from 1 to T threads and the ratio against torch at each count.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from ilpo import native
from ilpo.networks.vector import ActionRemapper
from ilpo.remapping.batched import ArnStack


def timed(stack: ArnStack, batch: tuple[torch.Tensor, ...], compiled: bool) -> float:
    start = time.perf_counter()
    if compiled:  # the loop itself, whatever takes() would say
        native.arn_loss_grads(stack.params, stack._grad_buffers(), *batch)
    else:
        os.environ["ILPO_NATIVE"] = "0"
        native.library.cache_clear()
        try:
            stack.loss_and_grads(*batch)
        finally:
            os.environ["ILPO_NATIVE"] = "1"
            native.library.cache_clear()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arns", type=int, default=300)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    if native.library() is None:
        raise SystemExit("no compiled loop here (no compiler, no prebuilt library)")
    torch.manual_seed(0)
    stack = ArnStack([ActionRemapper(2, 3, 3) for _ in range(args.arns)])
    batch = (
        torch.randn(args.arns, args.batch, 2),
        torch.randint(3, (args.arns, args.batch)),
        torch.randint(3, (args.arns, args.batch)),
    )
    print(f"{args.arns} ARNs, batch {args.batch}; build {native.report().model_dump_json()}")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    results: dict[tuple[str, int], list[float]] = {}
    for _ in range(args.repeats):
        for threads in (1, args.threads):
            torch.set_num_threads(threads)
            for path in ("native", "torch"):
                seconds = timed(stack, batch, compiled=path == "native")
                results.setdefault((path, threads), []).append(seconds)
    median = {key: statistics.median(v) * 1000 for key, v in results.items()}
    for (path, threads), ms in sorted(median.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        print(f"{path:>6} at {threads} thread(s): {ms:7.1f} ms")
    for threads in (1, args.threads):
        ratio = median[("torch", threads)] / median[("native", threads)]
        print(f"at {threads} thread(s): torch / native = {ratio:.2f}x")
    split = median[("native", 1)] / median[("native", args.threads)]
    print(f"native split over {args.threads} threads: {split:.2f}x its 1-thread speed")


if __name__ == "__main__":
    main()
