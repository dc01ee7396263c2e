"""Pong from pixels through the service and the dashboard, in a real headless Chromium.

A tiny ``ilpo/PongPixels-v0`` run submitted over REST trains in a real worker (the image
model, rendered dataset, remapping on frames); its run page shows the predicted next frame of
every latent action beside the real one. A vector dataset given to the pixel env is a 422.
(That a vector run's page has no frames card is checked on test_browser_dashboard.py's runs.)
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from test_browser import SCREENSHOTS, SHOTS, Page, _serve

from ilpo.config import DatasetConfig
from ilpo.data.datasets import record_dataset, save_dataset
from ilpo.testing import TINY_PIXEL_BUDGETS

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

# The tiny pixel run, less its evaluation at the end of the remapping budget: a greedy episode
# of pixel Pong costs as much as the rest of the run, and this test reads the predicted frames,
# not the return curve (step 0's evaluation and the final episode still run).
PIXEL_RUN = {
    **TINY_PIXEL_BUDGETS,
    "method": "ilpo",
    "remap": {**TINY_PIXEL_BUDGETS["remap"], "eval_every": 1000},
}


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    root = tmp_path_factory.mktemp("pixels")
    with _serve(root) as url:
        yield url, root / "data"


def test_pixel_run_page_shows_predicted_frames_per_latent(
    studio: tuple[str, Path], browser: Any
) -> None:
    url, data_dir = studio
    envs = {e["env_id"]: e for e in httpx.get(f"{url}/api/envs", timeout=10).json()}
    assert envs["ilpo/PongPixels-v0"]["pixels"] and envs["ilpo/PongPixels-v0"]["obs_shape"] == [
        64, 64, 2,
    ]  # fmt: skip

    # A vector Pong recording does not fit the pixel environment: 422 naming the problem.
    vector = save_dataset(
        record_dataset(DatasetConfig(env="ilpo/Pong-v0", size=40)), data_dir / "vector-pong.npz"
    )
    bad = httpx.post(
        f"{url}/api/runs", json={**TINY_PIXEL_BUDGETS, "dataset": vector.name}, timeout=30
    )
    assert bad.status_code == 422 and "not images" in bad.text, bad.text

    resp = httpx.post(f"{url}/api/runs", json=PIXEL_RUN, timeout=30)
    assert resp.status_code in (200, 201), resp.text
    run_id = resp.json()["id"]
    deadline = time.monotonic() + 180
    while (run := httpx.get(f"{url}/api/runs/{run_id}", timeout=10).json())["status"] not in (
        "succeeded", "failed", "stopped", "cancelled",
    ):  # fmt: skip
        assert time.monotonic() < deadline, f"run {run_id} still {run['status']}"
        time.sleep(0.5)
    assert run["status"] == "succeeded", run.get("error")
    frames = run["summary"]["frames"]
    assert frames["latents"] == 3 and len(frames["rows"]) == 3

    p = Page(browser, url)
    p.d.get("about:blank")
    p.d.get(f"{url}/#/runs/{run_id}")
    expected = len(frames["rows"]) * (2 + frames["latents"])  # current, real, one per z
    loaded = (
        "return [...document.querySelectorAll('.frames-card:not([hidden]) img.frame')]"
        ".filter(i => i.complete && i.naturalWidth === 64).length"
    )
    p.wait(lambda: p.js(loaded) == expected, 60, f"{expected} frames drawn")
    # Read in one script: the card may re-render (a late summary) between two Selenium calls.
    heads = (
        "return [...document.querySelectorAll('.frame-grid thead th')]"
        ".map(e => e.textContent.trim())"
    )
    want = ["state", "current", "real next", "z = 0", "z = 1", "z = 2"]
    p.wait(lambda: p.js(heads) == want, 10, f"frame grid headers {want}")
    first = frames["rows"][0]
    srcs = p.js(
        "return [...document.querySelectorAll('.frame-grid tbody tr')[0]"
        ".querySelectorAll('img')].map(i => i.getAttribute('src'))"
    )
    assert srcs == [
        f"/api/runs/{run_id}/artifacts/{name}"
        for name in (first["current"], first["real"], *first["predicted"])
    ]
    picked = p.js(
        "return document.querySelector(`.frame-grid tbody tr td[data-z='${arguments[0]}']`)"
        ".textContent",
        first["picked"],
    )
    assert "π" in picked
    p.shot("pixel-run-frames")
    if SCREENSHOTS:
        assert (SHOTS / "pixel-run-frames.png").exists()
