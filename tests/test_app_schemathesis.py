"""Property-based API tests: schemathesis against a real ``ilpo serve`` on loopback.

Every operation of the OpenAPI document gets generated requests (valid and invalid); the
checks hold the server to its document: no 5xx, only documented status codes, documented
content types, and replies that match their schema. The SSE operations are left out (a
live stream never ends; their content type is checked in test_app_hardening.py and
test_app_ingest.py).

Workers never run: the server has one slot, held by a run that ignores stop requests (the
fake pipeline's seed 7) with a long cancel grace, so the runs and analyses the fuzzer
submits stay queued and cost no CPU. The ingest operation gets an external run's id and
token, so its validation is reached too, and the reads of a run that run (with 3,000 points).

The server requires its token and every request carries it; ``--checks all``, with the
run-time checks the document cannot state (an environment the registry decides, a file that
exists, ...) excused by name in schemathesis_hooks.py, each one counted in the summary.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import MINIMAL_RUN, TESTS, Server, wait_for

SCHEMATHESIS = Path(sys.executable).with_name("schemathesis")
CHECKS = (
    "not_a_server_error,status_code_conformance,content_type_conformance,"
    "response_schema_conformance"
)

pytestmark = pytest.mark.skipif(not SCHEMATHESIS.exists(), reason="schemathesis not installed")


def fuzz(
    servers: Any, tmp_path: Path, *args: str, token: str | None = None, checks: str = CHECKS
) -> dict[str, Any]:
    env = {"ILPO_STUDIO_CANCEL_GRACE": "3600", "FAKE_STEP_SLEEP": "1"}
    if token is not None:  # the token server: every mutating request carries X-ILPO-Token
        env["ILPO_STUDIO_TOKEN"] = token
    server: Server = servers(fake=True, max_workers=1, env=env).start(timeout=60)
    if token is not None:
        server.http.headers["X-ILPO-Token"] = token
    blocker = server.submit({**MINIMAL_RUN, "seed": 7, "remap": {"steps": 100_000}})
    wait_for(lambda: server.run(blocker["id"])["status"] == "running", timeout=60)
    created = server.http.post("/api/runs/external", json={"name": "fuzzed ingest"}).json()
    if token is not None:
        args = (*args, "--header", f"X-ILPO-Token: {token}")
    config = tmp_path / "schemathesis.toml"
    run_id = created["run"]["id"]
    points = [{"step": step, "metrics": {"latent/loss_min": 1 / (step + 1), "eval/return": step}}
              for step in range(3000)]  # fmt: skip
    ingested = server.http.post(
        f"/api/ingest/{run_id}", json={"seq": 0, "points": points},
        headers={"Authorization": f"Bearer {created['ingest_token']}"},
    )  # fmt: skip
    assert ingested.status_code == 200, ingested.text
    config.write_text(
        "[[operations]]\n"
        'include-name = "POST /api/ingest/{job_id}"\n'
        f'parameters = {{ "path.job_id" = {run_id} }}\n'
        # the reads of a run get one that exists (its metrics are what the fuzzer ingested)
        "[[operations]]\n"
        'include-method = "GET"\n'
        'include-path-regex = "^/api/runs/\\\\{run_id\\\\}/"\n'
        f'parameters = {{ "path.run_id" = {run_id} }}\n'
    )
    report = tmp_path / "report.json"
    cmd = [
        str(SCHEMATHESIS), "--config-file", str(config), "--no-color", "run",
        f"{server.url}/openapi.json", "--checks", checks,
        "--exclude-path-regex", "stream$", "--workers", "1", "--seed", "9",
        "--header", f"Authorization: Bearer {created['ingest_token']}",
        "--request-timeout", "30", "--report-json-path", str(report), *args,
    ]  # fmt: skip
    # the run-time checks the document cannot state, excused by name (schemathesis_hooks.py;
    # imported here: it imports schemathesis, seconds of CPU at every pytest worker's collection)
    from schemathesis_hooks import EXCUSED_LOG

    excused = tmp_path / "excused.jsonl"
    hooks = {
        "SCHEMATHESIS_HOOKS": "schemathesis_hooks",
        "PYTHONPATH": str(TESTS),
        EXCUSED_LOG: str(excused),
    }
    out = subprocess.run(
        cmd, capture_output=True, text=True, timeout=1400, cwd=tmp_path, env={**os.environ, **hooks}
    )
    assert report.is_file(), out.stdout[-3000:] + out.stderr[-3000:]
    result = json.loads(report.read_text())
    lines = excused.read_text().splitlines() if excused.is_file() else []
    why = Counter((row["check"], row["operation"], row["why"]) for row in map(json.loads, lines))
    summary = (
        f"{result['operations']['tested']} operations, "
        f"{result['test_cases']['generated']} requests, failures: {result['failures']}, "
        f"errors: {result['errors']}, excused: {len(lines)} {dict(why)}"
    )
    print(f"schemathesis: {summary}")
    assert out.returncode == 0 and not result["failures"] and not result["errors"], (
        summary + "\n" + out.stdout[-6000:]
    )
    assert result["operations"]["tested"] >= 25
    assert server.http.get("/api/health").status_code == 200
    assert "Traceback" not in server.log.read_text()
    return result


TOKEN = "fuzzing-studio-token"


def test_schemathesis_fast(servers: Any, tmp_path: Path) -> None:
    """Every check, bounded: a few generated requests per operation (about 20 s)."""
    fuzz(
        servers, tmp_path, "--phases", "examples,fuzzing", "--max-examples", "4",
        token=TOKEN, checks="all",
    )  # fmt: skip


@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_schemathesis_thorough(servers: Any, tmp_path: Path) -> None:
    """Every check schemathesis has (the document's statuses, content types and schemas;
    schema-valid requests accepted and invalid ones refused; unsupported methods and their
    Allow; missing headers; ...) against a server that requires its token, with boundary
    values of every parameter (coverage phase) and more random requests: 0 failures (the
    run-time checks the document cannot state are excused by name: schemathesis_hooks.py)."""
    result = fuzz(
        servers, tmp_path, "--phases", "examples,coverage,fuzzing", "--max-examples", "30",
        token=TOKEN, checks="all",
    )  # fmt: skip
    assert result["test_cases"]["generated"] > 1000
