"""Collapse alerts: the webhook (a real loopback HTTP receiver) and the latent monitor of
external models (``IngestBatch.latents``, ``StudioSink.latents``)."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest
from app_fixtures import MINIMAL_RUN, FakeExecutor, ingest, make_settings, started, wait_for
from fastapi.testclient import TestClient

from app.alerts import CollapseAlert, WebhookSender
from app.main import create_app


class Receiver:
    """An http.server on 127.0.0.1 that records JSON bodies; the first ``fail`` POSTs get 500."""

    def __init__(self, fail: int = 0) -> None:
        self.bodies: list[dict[str, Any]] = []
        self.attempts = 0
        self.fail = fail
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                length = int(self.headers["Content-Length"])
                body = json.loads(self.rfile.read(length))
                if self.path != "/hook":  # a stray worker of another test, on a reused port
                    self.send_response(404)
                    self.end_headers()
                    return
                receiver.attempts += 1
                if receiver.attempts <= receiver.fail:
                    self.send_response(500)
                else:
                    receiver.bodies.append(body)
                    self.send_response(204)
                self.end_headers()

            def log_message(self, *args: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/hook"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def receiver() -> Iterator[Receiver]:
    r = Receiver()
    yield r
    r.close()


def alert(run_id: int) -> CollapseAlert:
    return CollapseAlert(run_id=run_id, message="mode collapse", time=1.0)


def test_sender_delivers_once_per_run(receiver: Receiver) -> None:
    sender = WebhookSender(receiver.url, backoff=0.01)
    try:
        assert sender.notify(alert(1)) is True
        assert sender.notify(alert(1)) is False  # deduplicated
        assert sender.notify(alert(2)) is True
        assert sender.wait_idle()
    finally:
        sender.close()
    assert [b["run_id"] for b in receiver.bodies] == [1, 2]
    assert receiver.bodies[0]["event"] == "collapse" and receiver.attempts == 2


def test_sender_retries_a_500_with_backoff() -> None:
    receiver = Receiver(fail=2)
    sender = WebhookSender(receiver.url, retries=3, backoff=0.01)
    try:
        sender.notify(alert(7))
        assert sender.wait_idle()
    finally:
        sender.close()
        receiver.close()
    assert receiver.attempts == 3 and [b["run_id"] for b in receiver.bodies] == [7]
    assert sender.delivered == [7] and sender.failed == []


def test_sender_gives_up_after_its_retries() -> None:
    receiver = Receiver(fail=10)
    sender = WebhookSender(receiver.url, retries=2, backoff=0.01)
    try:
        sender.notify(alert(3))
        assert sender.wait_idle()
    finally:
        sender.close()
        receiver.close()
    assert receiver.attempts == 3 and receiver.bodies == [] and sender.failed == [3]


def test_a_collapsing_run_posts_the_webhook_once(tmp_path: Path, receiver: Receiver) -> None:
    settings = make_settings(
        tmp_path, collapse_webhook=receiver.url, webhook_backoff=0.01,
        public_url="http://studio.test:8000",
    )  # fmt: skip
    executor = FakeExecutor()
    with TestClient(create_app(settings, executor)) as client:
        run = client.post("/api/runs", json=MINIMAL_RUN).json()
        spec = started(executor, run["id"])
        collapse = {"kind": "collapse", "message": "mode collapse at latent step 760"}
        ingest(client, run["id"], spec.token, {"seq": 1, "events": [collapse]})
        ingest(client, run["id"], spec.token, {"seq": 1, "events": [collapse]})  # a retry
        # a second collapse after a recovery alerts no more
        recovered = {"kind": "recovered", "message": "ok"}
        ingest(client, run["id"], spec.token, {"seq": 2, "events": [recovered, collapse]})
        wait_for(lambda: receiver.bodies)
        client.app.state.studio.alerts.wait_idle()
    assert len(receiver.bodies) == 1
    body = receiver.bodies[0]
    assert body["run_id"] == run["id"] and body["message"].endswith("step 760")
    assert body["url"] == f"http://studio.test:8000/#/runs/{run['id']}"
    assert body["env"] == "CartPole-v1" and body["method"] == "ilpo-mp"


def test_external_latents_become_signals_and_a_collapse(tmp_path: Path, receiver: Receiver) -> None:
    settings = make_settings(tmp_path, collapse_webhook=receiver.url, webhook_backoff=0.01)
    config = {"log_every": 2, "collapse": {"window": 4, "warmup": 0, "patience": 1}}
    with TestClient(create_app(settings, FakeExecutor())) as client:
        created = client.post(
            "/api/runs/external", json={"name": "vq", "config": config}
        ).json()  # fmt: skip
        run_id, token = created["run"]["id"], created["ingest_token"]
        # two healthy batches (codes 0..3 of 4, then counts), then 6 batches on code 2
        batches = [
            {"step": 1, "n_latents": 4, "choices": [0, 1, 2, 3], "winners": [0, 1, 2, 0]},
            {"step": 2, "n_latents": 4, "counts": [1, 1, 1, 1]},
        ] + [{"step": s, "n_latents": 4, "choices": [2, 2, 2, 2]} for s in range(3, 9)]
        assert ingest(client, run_id, token, {"seq": 1, "latents": batches[:2]}).is_success
        assert ingest(client, run_id, token, {"seq": 1, "latents": batches[:2]}).is_success
        assert ingest(client, run_id, token, {"seq": 2, "latents": batches[2:]}).is_success
        series = client.get(f"/api/runs/{run_id}/metrics").json()["series"]
        out_of_range = {"step": 9, "n_latents": 4, "choices": [5]}
        bad = ingest(client, run_id, token, {"seq": 3, "latents": [out_of_range]})
        events = client.get(f"/api/runs/{run_id}/events").json()
        wait_for(lambda: receiver.bodies)
    # the retried first batch was counted once: window 1 = steps 1-2, uniform usage
    perplexity = series["latent/perplexity"]
    assert perplexity["steps"] == [2, 4, 6, 8]
    assert perplexity["values"][0] == pytest.approx(1.0)
    assert perplexity["values"][-1] == pytest.approx(0.25)
    assert series["latent/agreement"]["values"] == [pytest.approx(3 / 4)]
    assert series["latent/unique_latents"]["values"][0] == pytest.approx(4.0)
    assert series["latent/dead_latents"]["values"][-1] == 0.0  # dead_after 100 steps
    # perplexity alone flags at step 4 (no quorum: the other voters need probs or
    # predictions); the unique latents fill their window of 4 batches at step 6
    kinds = [e["kind"] for e in events]
    assert kinds.count("collapse") == 1
    assert bad.status_code == 422 and "0..3" in bad.text
    assert receiver.bodies[0]["run_id"] == run_id
