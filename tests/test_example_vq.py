"""examples/vq_latent_actions.py against a real server: a non-ILPO latent-action model sends
its per-batch codes through ``StudioSink.latents``; the server computes the collapse signals
and the verdict with ``ilpo.diagnostics`` and stores them as the run's own series."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import httpx
from app_fixtures import REPO, servers  # noqa: F401  (the fixture)


def test_vq_example_shows_its_codebook_collapse(servers, tmp_path: Path) -> None:  # noqa: F811
    server = servers().start()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    args = [
        sys.executable, str(REPO / "examples" / "vq_latent_actions.py"), "--url", server.url,
        "--steps", "400", "--size", "600", "--codes", "8", "--window", "50",
    ]  # fmt: skip
    out = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    run_id = int(out.stdout.split("run #")[1].split(":")[0])
    run = httpx.get(f"{server.url}/api/runs/{run_id}", timeout=10).json()
    assert run["status"] == "succeeded" and run["external"]
    series = httpx.get(f"{server.url}/api/runs/{run_id}/metrics", timeout=10).json()["series"]
    # one window every 10 batches, computed by the server from the codes alone
    assert len(series["latent/perplexity"]["steps"]) == 40
    for key in ("latent/unique_latents", "latent/dead_latents", "latent/idle/0", "vq/loss_recon"):
        assert key in series, key
    # the codebook collapses: most of the 8 codes die (never chosen for 100 batches)
    assert series["latent/dead_latents"]["values"][-1] >= 4
    assert series["latent/perplexity"]["values"][-1] < 0.5
    verdict = run["summary"]["collapse"]
    assert verdict["steps"] == 400 and verdict["evidence"][0]["signal"] == "unique_latents"
    used = run["summary"]["codes_used"]
    assert f"codes used: {used} of 8" in out.stdout
