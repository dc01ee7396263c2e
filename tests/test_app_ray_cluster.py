"""Runs on a real Ray cluster (``ray start --head`` here) outlive the server.

The server connects with ``RAY_ADDRESS``; each job runs in a detached, named actor. The server is
stopped in the middle of two runs: one is still training when it comes back, the other ends
while it is down. The restarted server adopts both by name, follows the first one's metrics
and reconciles the second from the report its worker held back: every point arrives once.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import MINIMAL_RUN, REPO, TESTS, Server, free_port, missing_service, wait_for

# find_spec, not importorskip: every pytest worker collects this module, and importing ray
# costs each of them half a second of CPU
NO_RAY = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None, reason="Ray is not installed (the `ray` extra)"
)

# ~27 s on an idle 2-core machine, ~75 s on a loaded one (ray start alone ~25 s): over the
# default suite's budget, so `-m slow` (docs/service.md); tests/test_app_ray.py keeps a real
# Ray run in the default suite, tests/test_app_faults.py the adoption after a restart.
pytestmark = [pytest.mark.ray, pytest.mark.slow, NO_RAY]


def _ray_cli() -> str | None:
    import sys

    candidate = Path(sys.executable).with_name("ray")
    return str(candidate) if candidate.exists() else shutil.which("ray")


@pytest.fixture
def cluster() -> Iterator[str]:
    """A one-node cluster with 2 CPUs on free loopback ports; stopped and removed at the end."""
    ray = _ray_cli()
    if ray is None:
        missing_service("the `ray` command is not installed")
    tmp = Path(tempfile.mkdtemp(prefix="rc", dir="/tmp"))  # short: socket path limits
    port = free_port()
    env = dict(os.environ)
    # the workers import the app and the fake pipeline from this checkout
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), str(TESTS)])
    env["FAKE_STEP_SLEEP"] = "0.05"
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    env.pop("RAY_ADDRESS", None)
    args = [
        ray, "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port),
        "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats",
        "--temp-dir", str(tmp), "--ray-client-server-port", str(free_port()),
        "--dashboard-agent-listen-port", str(free_port()),
        "--dashboard-agent-grpc-port", str(free_port()),
        "--metrics-export-port", str(free_port()),
        "--runtime-env-agent-port", str(free_port()),
        "--min-worker-port", "0", "--max-worker-port", "0",
    ]  # fmt: skip
    started = subprocess.run(args, env=env, capture_output=True, text=True, timeout=120)
    try:
        if started.returncode != 0:
            missing_service(f"ray start failed: {(started.stdout + started.stderr)[-1500:]}")
        yield f"127.0.0.1:{port}"
    finally:
        _stop_cluster(tmp)


def _stop_cluster(tmp: Path) -> None:
    # `ray stop` would end every Ray instance of this machine's user: end ours, found by its
    # temp dir on their command lines. A throw-away cluster: no graceful stop needed.
    for entry in Path("/proc").glob("[0-9]*"):
        with contextlib.suppress(OSError):
            if str(tmp).encode() in (entry / "cmdline").read_bytes():
                os.kill(int(entry.name), signal.SIGKILL)
    shutil.rmtree(tmp, ignore_errors=True)


def test_runs_outlive_a_server_restart(
    servers: Callable[..., Server], cluster: str, tmp_path: Path
) -> None:
    # given a server on the cluster, and two runs training in its actors: a long and a short one
    env = {"RAY_ADDRESS": cluster, "FAKE_STEP_SLEEP": "0.05"}
    port = free_port()
    first = servers(executor="ray", fake=True, port=port, env=env).start(timeout=60)
    long_run = first.submit({**MINIMAL_RUN, "remap": {"steps": 300}})  # ~15 s
    short_run = first.submit({**MINIMAL_RUN, "seed": 1, "remap": {"steps": 60}})  # ~3 s
    for run in (long_run, short_run):
        first.wait(run["id"], ("running",), timeout=90)
        wait_for(lambda r=run: first.run(r["id"])["metric_points"] > 0, timeout=90)
    refs = {r["id"]: first.run(r["id"])["worker_ref"] for r in (long_run, short_run)}
    assert all(ref.startswith("ray:actor:ilpo-job-") for ref in refs.values())

    # when the server stops while both train, and stays down until the short run has ended
    first.stop(signal.SIGTERM, timeout=60)
    assert first.proc is not None and first.proc.returncode in (0, -signal.SIGTERM)
    time.sleep(6)
    second = servers(executor="ray", fake=True, port=port, env=env).start(timeout=60)

    # then the restarted server adopted both actors by name (nothing was marked crashed)
    for run_id, ref in refs.items():
        body = second.run(run_id)
        assert body["status"] in ("running", "succeeded"), (body["status"], body["error"])
        assert body["worker_ref"] == ref
    events = second.http.get(f"/api/runs/{long_run['id']}/events").json()
    assert any("adopted" in e["message"] for e in events)
    # the long run is followed live again: its points keep coming in after the restart
    seen = second.run(long_run["id"])["metric_points"]
    wait_for(lambda: second.run(long_run["id"])["metric_points"] > seen, timeout=60)
    # and both end succeeded with every point once: 2 series per step + eval/return
    for run, steps in ((short_run, 60), (long_run, 300)):
        done = second.wait(run["id"], ("succeeded", "failed", "crashed"), timeout=120)
        assert done["status"] == "succeeded", (done["error"], done["log_tail"])
        assert done["metric_points"] == 2 * steps + 1
        assert done["summary"]["steps"] == steps and done["final_return"] == 42.0
        series = second.http.get(
            f"/api/runs/{run['id']}/metrics", params={"keys": "latent/loss_min"}
        ).json()["series"]["latent/loss_min"]
        assert series["steps"] == list(range(1, steps + 1))
    # their actors are gone once reconciled (no CPU held on the cluster)
    import ray

    ray.init(address=cluster, namespace="ilpo-studio", include_dashboard=False)
    try:
        for ref in refs.values():
            name = ref.removeprefix("ray:actor:")

            def gone(name: str = name) -> bool:
                try:
                    ray.get_actor(name, namespace="ilpo-studio")
                except ValueError:
                    return True
                return False

            wait_for(gone, timeout=30, interval=0.2)
    finally:
        ray.shutdown()
    # the first server's graceful stop was checked above; the cluster goes with the test
    second.stop(signal.SIGKILL)
