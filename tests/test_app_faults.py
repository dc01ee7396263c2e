"""Fault tests with real server and worker processes (the fake pipeline: fast, no torch).

What must happen in an order is ordered by events, not by wall-clock deadlines a loaded
machine breaks: a run that must still be active when the test acts is held at its end
(``FAKE_HOLD``) until the test releases it; parallel workers meet at a start barrier
(``FAKE_PEERS``); waits have generous timeouts that only catch a hang.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import (
    MINIMAL_RUN,
    REPO,
    Server,
    free_port,
    is_worker,
    kill_pids,
    serving,
    wait_for,
    workers_of,
)


def long_run(steps: int = 300, seed: int = 0) -> dict[str, Any]:
    """With FAKE_STEP_SLEEP 0.01: about steps / 100 seconds."""
    return {**MINIMAL_RUN, "seed": seed, "remap": {"steps": steps}}


def reporting(server: Server, run_id: int, points: int = 1) -> dict[str, Any]:
    def check() -> dict[str, Any] | None:
        run = server.run(run_id)
        return run if run["status"] == "running" and run["metric_points"] >= points else None

    return wait_for(check, timeout=30, interval=0.05)


def pid_of(run: dict[str, Any]) -> int:
    return int(run["worker_ref"].split(":")[1])


@pytest.fixture(scope="module")
def plain(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """One server for the tests that need no setting of their own (a 1 s cancel grace: only
    the forced-kill test waits it out); each leaves its runs finished and workers gone."""
    data = tmp_path_factory.mktemp("plain") / "data"
    with serving(data, fake=True, env={"ILPO_STUDIO_CANCEL_GRACE": "1"}) as server:
        yield server


def finished(server: Server, run: dict[str, Any]) -> dict[str, Any]:
    """Waits for the run's end and its worker's exit (the next test on the server sees none)."""
    done = server.wait(run["id"], ("cancelled", "crashed", "failed", "succeeded"))
    wait_for(lambda: not is_worker(pid_of(run)), timeout=30)
    return done


def test_kill_9_worker_is_crashed_and_others_go_on(
    servers: Callable[..., Server], tmp_path: Path
) -> None:
    # given two runs training at once (both held at their end: active until released)
    hold = tmp_path / "hold"
    hold.mkdir()
    server = servers(max_workers=2, fake=True, env={"FAKE_HOLD": str(hold)}).start()
    victim = server.submit(long_run(2000))
    other = server.submit(long_run(150, seed=1))
    running_victim = reporting(server, victim["id"], points=20)
    reporting(server, other["id"])
    # when the victim's worker is killed with SIGKILL
    os.kill(pid_of(running_victim), signal.SIGKILL)
    # then it is marked crashed from its exit (SIGKILL; not from a heartbeat timeout, 30 s
    # here), with what it printed last
    crashed = server.wait(victim["id"], ("crashed", "failed", "succeeded"))
    assert crashed["status"] == "crashed"
    assert "SIGKILL" in crashed["error"]
    assert "heartbeat" not in crashed["error"]
    assert "fake pipeline: 2000 steps" in crashed["log_tail"]
    # and its metrics so far are kept
    kept = server.http.get(f"/api/runs/{victim['id']}/metrics", params={"keys": "latent/loss_min"})
    assert len(kept.json()["series"]["latent/loss_min"]["steps"]) >= 10
    # and the other run goes on to succeed
    assert server.run(other["id"])["status"] == "running"
    (hold / "release-1").touch()
    assert server.wait(other["id"], ("succeeded", "failed", "crashed"))["status"] == "succeeded"


def test_workers_train_at_a_lower_cpu_priority_than_the_server(plain: Server) -> None:
    # issue 29 (1): trainings on every core must not starve the server the dashboard reads
    server = plain
    run = reporting(server, server.submit(long_run(2000))["id"])
    assert server.proc is not None
    server_nice = os.getpriority(os.PRIO_PROCESS, server.proc.pid)
    worker_nice = os.getpriority(os.PRIO_PROCESS, pid_of(run))
    assert worker_nice >= min(server_nice + 10, 19)  # 19: the lowest priority there is
    assert worker_nice > server_nice or server_nice == 19
    # and across sessions: under Linux's autogroup scheduler a worker (its own session) with
    # only a niceness still took as much CPU as the browser beside it (issue 29 (1), again)
    if autogroups():
        worker_group = autogroup_nice(pid_of(run))
        assert worker_group >= min(autogroup_nice(server.proc.pid) + 10, 19), worker_group
    server.http.post(f"/api/runs/{run['id']}/cancel")
    finished(server, run)


def autogroups() -> bool:
    """Whether this kernel shares the CPU between sessions first (CONFIG_SCHED_AUTOGROUP on)
    and says so: a sandboxed ``/proc`` (CI's) can list ``autogroup`` and read it empty."""
    flag = Path("/proc/sys/kernel/sched_autogroup_enabled")
    on = flag.exists() and flag.read_text().strip() == "1"
    return on and read_autogroup_nice(os.getpid()) is not None


def read_autogroup_nice(pid: int) -> int | None:
    # "/autogroup-123 nice 10"; None where the file is missing or says nothing
    try:
        return parse_autogroup(Path(f"/proc/{pid}/autogroup").read_text())
    except OSError:
        return None


def parse_autogroup(text: str) -> int | None:
    found = re.fullmatch(r"\S+ nice (-?\d+)\s*", text)
    return int(found.group(1)) if found else None


def test_an_autogroup_file_that_says_nothing_is_no_autogroup() -> None:
    # CI's sandbox listed /proc/<pid>/autogroup and read it empty: an IndexError failed two
    # tests there instead of skipping their autogroup checks
    assert parse_autogroup("/autogroup-11451 nice 10\n") == 10
    assert parse_autogroup("/autogroup-7 nice -3\n") == -3
    assert parse_autogroup("") is None
    assert parse_autogroup("\n") is None


def autogroup_nice(pid: int) -> int:
    nice = read_autogroup_nice(pid)
    assert nice is not None, f"/proc/{pid}/autogroup says no niceness"
    return nice


def test_lowering_a_workers_priority_leaves_the_callers_session_alone(tmp_path: Path) -> None:
    """``lower_priority`` run by a process that does not lead its session (a notebook, a test
    calling ``run_job``) lowers that process only, never its whole session's autogroup; a
    session leader (every local worker) lowers its autogroup too."""
    if not autogroups():
        pytest.skip("this kernel has no autogroup scheduler")
    probe = (
        "import os, sys\n"
        "if sys.argv[1] == 'leader': os.setsid()\n"
        "from app.worker import lower_priority\n"
        "lower_priority(7)\n"
        "group = open('/proc/self/autogroup').read().split()[-1]\n"
        "print(os.getpriority(os.PRIO_PROCESS, 0), group)\n"
    )
    base = os.getpriority(os.PRIO_PROCESS, 0)
    group = autogroup_nice(os.getpid())
    out = {}
    for mode in ("leader", "member"):
        cmd = [sys.executable, "-c", probe, mode]
        done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
        out[mode] = [int(x) for x in done.stdout.split()]
    want = min(base + 7, 19)
    assert out["leader"] == [want, want]
    assert out["member"] == [want, group]
    assert autogroup_nice(os.getpid()) == group


def test_a_failing_pipeline_is_failed_with_its_traceback(plain: Server) -> None:
    server = plain
    run = server.submit(long_run(20, seed=13))
    done = server.wait(run["id"], ("failed", "crashed", "succeeded"))
    assert done["status"] == "failed"
    assert done["error"].startswith("ValueError: the fake pipeline failed on purpose")
    assert "Traceback" in done["log_tail"]


def test_cancel_stops_gracefully(servers: Callable[..., Server]) -> None:
    # a grace no loaded machine runs out of: the worker must stop itself, never be killed
    server = servers(fake=True, env={"ILPO_STUDIO_CANCEL_GRACE": "60"}).start()
    run = server.submit(long_run(50_000))
    live = reporting(server, run["id"], points=10)
    resp = server.http.post(f"/api/runs/{run['id']}/cancel")
    assert resp.status_code == 202 and resp.json()["cancel_requested"] is True
    done = server.wait(run["id"], ("cancelled", "crashed", "failed", "succeeded"))
    assert done["status"] == "cancelled"
    assert done["summary"]["status"] == "stopped"  # the pipeline ended itself cleanly
    events = server.http.get(f"/api/runs/{run['id']}/events").json()
    assert not any("killed" in e["message"] for e in events)
    assert done["summary"]["steps"] < 50_000
    wait_for(lambda: not is_worker(pid_of(live)), timeout=30)


def test_cancel_kills_a_worker_that_ignores_it(plain: Server) -> None:
    server = plain  # a 1 s cancel grace
    run = server.submit(long_run(50_000, seed=7))  # seed 7: ignores stop and SIGTERM
    live = reporting(server, run["id"], points=10)
    server.http.post(f"/api/runs/{run['id']}/cancel")
    done = server.wait(run["id"], ("cancelled", "crashed", "failed", "succeeded"))
    assert done["status"] == "cancelled"
    events = server.http.get(f"/api/runs/{run['id']}/events").json()
    assert any("killed" in e["message"] for e in events)
    wait_for(lambda: not is_worker(pid_of(live)), timeout=30)


def test_server_restart_mid_run_adopts_the_worker(
    servers: Callable[..., Server], tmp_path: Path
) -> None:
    # given a run in progress (held at its end: it outlasts however slow the restart is)
    port = free_port()
    hold = tmp_path / "hold"
    hold.mkdir()
    env = {"FAKE_HOLD": str(hold)}
    first = servers(port=port, fake=True, env=env).start()
    run = first.submit(long_run(400))
    live = reporting(first, run["id"], points=20)
    # when the server dies (kill -9) and a new one starts on the same data directory
    first.stop(signal.SIGKILL)
    second = servers(port=port, fake=True, env=env).start()
    # then the run is reconciled: its worker is adopted and finishes, no point lost or doubled
    adopted = second.run(run["id"])
    assert adopted["status"] == "running" and adopted["worker_ref"] == live["worker_ref"]
    (hold / "release-0").touch()
    done = second.wait(run["id"], ("succeeded", "crashed", "failed"))
    assert done["status"] == "succeeded", done
    assert done["metric_points"] == 2 * 400 + 1
    events = second.http.get(f"/api/runs/{run['id']}/events").json()
    assert any("adopted" in e["message"] for e in events)


def test_server_restart_after_the_worker_died_marks_it_crashed(
    servers: Callable[..., Server],
) -> None:
    port = free_port()
    first = servers(port=port, fake=True).start()
    run = first.submit(long_run(5000))
    live = reporting(first, run["id"], points=5)
    first.stop(signal.SIGKILL)
    os.killpg(pid_of(live), signal.SIGKILL)
    wait_for(lambda: not is_worker(pid_of(live)), timeout=30)
    second = servers(port=port, fake=True).start()
    done = second.run(run["id"])
    assert done["status"] == "crashed" and "server restarted" in done["error"]
    assert done["metric_points"] >= 5


def test_concurrent_submissions_all_finish_bounded(
    servers: Callable[..., Server], tmp_path: Path
) -> None:
    # given a server running at most 2 workers (each starts its steps once 2 have started:
    # a 0.3 s run overlaps another however slowly the machine starts workers)
    marks = tmp_path / "marks"
    env = {"FAKE_MARKS": str(marks), "FAKE_PEERS": "2"}
    server = servers(max_workers=2, fake=True, env=env).start()
    # when 5 runs are submitted at once (more than twice the limit: some must queue)
    ids: list[int] = []
    lock = threading.Lock()

    def submit(i: int) -> None:
        run = server.submit(long_run(30, seed=100 + i))
        with lock:
            ids.append(run["id"])

    threads = [threading.Thread(target=submit, args=(i,)) for i in range(5)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(ids)) == 5
    # then all finish
    done = [
        server.wait(i, ("succeeded", "failed", "crashed", "cancelled"), timeout=90) for i in ids
    ]
    assert [d["status"] for d in done] == ["succeeded"] * 5

    # and at most 2 ever ran together: by the server's records and by the workers' own clocks
    def max_overlap(intervals: list[tuple[float, float]]) -> int:
        edges = sorted([(a, 1) for a, _ in intervals] + [(b, -1) for _, b in intervals])
        best = cur = 0
        for _, delta in edges:
            cur += delta
            best = max(best, cur)
        return best

    assert max_overlap([(d["started_at"], d["finished_at"]) for d in done]) <= 2
    assert len(list(marks.glob("*.start"))) == 5
    worker_clock = [tuple(json.loads(p.read_text())) for p in marks.glob("*.json")]
    assert len(worker_clock) == 5
    assert max_overlap(worker_clock) == 2  # parallel, and bounded


def test_global_stream_reports_every_status_change(plain: Server) -> None:
    import httpx
    from test_app_e2e import sse_events

    server = plain  # the earlier tests' runs and workers are done: the stream has only this one
    seen: list[tuple[int, str]] = []
    others: list[tuple[str, int]] = []
    with httpx.stream("GET", f"{server.url}/api/stream", timeout=30) as resp:
        assert resp.status_code == 200
        run = server.submit(long_run(10))
        for event, data in sse_events(resp.iter_lines()):
            if event != "status":  # the run's progress and events, with its id
                others.append((event, data["job_id"]))
                continue
            seen.append((data["id"], data["status"]))
            if data["status"] == "succeeded":
                break
    assert [s for i, s in seen if i == run["id"]] == ["queued", "running", "succeeded"]
    assert {e for e, _ in others} == {"progress", "event"}
    assert {i for _, i in others} == {run["id"]}


def test_the_fixtures_find_every_worker_of_a_data_dir_a_group_worker_too(tmp_path: Path) -> None:
    # A sweep's group worker is no run in /api/runs, which is all the fixtures listed: the
    # group that test_concurrent_resumes_create_the_missing_members_once resumed as it ended
    # outlived it, retrying its report to the stopped server for two minutes.
    spec = tmp_path / "data" / "jobs" / "7" / "spec.json"
    worker = subprocess.Popen(
        [sys.executable, "-c", "import time; time.sleep(120)", "app.worker", str(spec)],
        start_new_session=True,  # as the local executor starts them
    )
    try:
        wait_for(lambda: worker.pid in workers_of(tmp_path / "data"), timeout=30)
        assert worker.pid not in workers_of(tmp_path / "dat")
        assert worker.pid not in workers_of(tmp_path / "other")
        kill_pids(workers_of(tmp_path / "data"))
        assert worker.wait(30) == -signal.SIGKILL
    finally:
        if worker.poll() is None:
            worker.kill()
