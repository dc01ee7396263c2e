"""Property-based API tests: schemathesis against a real ``ilpo serve`` on loopback.

Every operation of the OpenAPI document gets generated requests (valid and invalid); the
checks hold the server to its document: no 5xx, only documented status codes, documented
content types, and replies that match their schema. The SSE operations are left out (a
live stream never ends; their content type is checked in test_app_hardening.py and
test_app_ingest.py).

Workers never run: the server has one slot, held by a run that ignores stop requests (the
fake pipeline's seed 7) with a long cancel grace, so the runs and analyses the fuzzer
submits stay queued and cost no CPU. The ingest operation gets an external run's id and
token, so its validation is reached too.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from app_fixtures import *  # noqa: F403
from app_fixtures import MINIMAL_RUN, Server, wait_for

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
    config.write_text(
        "[[operations]]\n"
        'include-name = "POST /api/ingest/{job_id}"\n'
        f'parameters = {{ "path.job_id" = {created["run"]["id"]} }}\n'
    )
    report = tmp_path / "report.json"
    cmd = [
        str(SCHEMATHESIS), "--config-file", str(config), "--no-color", "run",
        f"{server.url}/openapi.json", "--checks", checks,
        "--exclude-path-regex", "stream$", "--workers", "1", "--seed", "9",
        "--header", f"Authorization: Bearer {created['ingest_token']}",
        "--request-timeout", "30", "--report-json-path", str(report), *args,
    ]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert report.is_file(), out.stdout[-3000:] + out.stderr[-3000:]
    result = json.loads(report.read_text())
    summary = (
        f"{result['operations']['tested']} operations, "
        f"{result['test_cases']['generated']} requests, failures: {result['failures']}, "
        f"errors: {result['errors']}"
    )
    print(f"schemathesis: {summary}")
    assert out.returncode == 0 and not result["failures"] and not result["errors"], (
        summary + "\n" + out.stdout[-6000:]
    )
    assert result["operations"]["tested"] >= 25
    assert server.http.get("/api/health").status_code == 200
    assert "Traceback" not in server.log.read_text()
    return result


def test_schemathesis_fast(servers: Any, tmp_path: Path) -> None:
    """Bounded: a few generated requests per operation (about 20 s)."""
    fuzz(servers, tmp_path, "--phases", "examples,fuzzing", "--max-examples", "4")


@pytest.mark.slow
def test_schemathesis_thorough(servers: Any, tmp_path: Path) -> None:
    """Boundary values of every parameter (coverage phase) and more random requests."""
    result = fuzz(
        servers, tmp_path, "--phases", "examples,coverage,fuzzing", "--max-examples", "30"
    )
    assert result["test_cases"]["generated"] > 1000


@pytest.mark.slow
def test_schemathesis_all_checks_on_the_token_server(servers: Any, tmp_path: Path) -> None:
    """Every check schemathesis has (unsupported methods and their Allow, negative data
    rejected, missing headers, ...) against a server that requires its token, but one:
    positive_data_acceptance still finds the schema looser than validation (issue 30 item
    14: a known env id, seeds 1-1000, a dataset that exists are checked by validators the
    JSON schema does not express)."""
    fuzz(
        servers, tmp_path, "--phases", "examples,fuzzing", "--max-examples", "10",
        "--exclude-checks", "positive_data_acceptance",
        token="fuzzing-studio-token", checks="all",
    )  # fmt: skip
