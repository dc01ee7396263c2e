"""The Ray executor runs the tiny run on a local Ray instance (started and shut down by the
server: ``ray.init(num_cpus=1, include_dashboard=False)``). Deselect with ``-m "not ray"``."""

from __future__ import annotations

import contextlib
import importlib.util
import os
import shutil
import signal
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import TINY_RUN, Server, wait_for
from test_app_e2e import follow

# find_spec, not importorskip: every pytest worker collects this module, and importing ray
# costs each of them half a second of CPU
NO_RAY = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None, reason="Ray is not installed (the `ray` extra)"
)

pytestmark = [pytest.mark.ray, NO_RAY]


def descendants(root: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            stat = (entry / "stat").read_text().rsplit(")", 1)[-1].split()
        except OSError:
            continue
        if stat[0] != "Z":  # zombies are dead already
            children.setdefault(int(stat[1]), []).append(int(entry.name))
    out, stack = [], list(children.get(root, []))
    while stack:
        pid = stack.pop()
        out.append(pid)
        stack.extend(children.get(pid, []))
    return out


def alive(pids: list[int]) -> list[int]:
    out = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0]
        except OSError:
            continue
        if state != "Z":
            out.append(pid)
    return out


@pytest.fixture
def ray_tmp() -> Iterator[Path]:
    # A short path of its own: Ray's socket paths have a length limit, and the marker tells
    # this test's Ray processes from any other.
    path = Path(tempfile.mkdtemp(prefix="rt", dir="/tmp"))
    yield path
    shutil.rmtree(path, ignore_errors=True)


def test_tiny_run_on_a_local_ray_instance(servers: Callable[..., Server], ray_tmp: Path) -> None:
    # given a server whose executor is a local Ray instance with one CPU
    server = servers(
        executor="ray",
        env={"ILPO_STUDIO_RAY_NUM_CPUS": "1", "RAY_TMPDIR": str(ray_tmp), "RAY_ADDRESS": ""},
    ).start()
    # when the tiny run is submitted
    run = server.submit(TINY_RUN)
    events = follow(f"{server.url}/api/runs/{run['id']}/stream", timeout=180)
    # then it ran as a Ray task and reported like a local worker
    done = server.run(run["id"])
    assert done["status"] == "succeeded", (done["error"], done["log_tail"])
    assert done["executor"] == "ray" and done["worker_ref"].startswith("ray:")
    assert any(e == "metrics" and "latent/unique_latents" in d["series"] for e, d in events)
    series = server.http.get(
        f"/api/runs/{run['id']}/metrics", params={"keys": "latent/unique_latents"}
    ).json()["series"]
    assert series["latent/unique_latents"]["values"]
    # its printed lines came over ingest into the job's log
    assert (
        "[worker] finished: succeeded"
        in server.http.get(f"/api/runs/{run['id']}/logs").json()["text"]
    )
    # and Ray (gcs, raylet, agents, workers: all started below the server) shuts down with it
    assert server.proc is not None
    ray_pids = descendants(server.proc.pid)
    assert len(ray_pids) >= 3
    server.stop(signal.SIGTERM, timeout=60)
    assert server.proc.returncode in (0, -signal.SIGTERM)  # uvicorn re-raises the signal
    try:
        wait_for(lambda: not alive(ray_pids), timeout=30, interval=0.2)
    finally:
        left = {p: Path(f"/proc/{p}/comm").read_text().strip() for p in alive(ray_pids)}
        for pid in left:  # do not leave them behind when the assertion fails
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        assert not left, f"left running after the server stopped: {left}"
