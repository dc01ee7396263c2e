"""The SSE messages are the models of ``app.sse``: what the streams send validates against
them, and the OpenAPI schema documents them (``SseMessage``, referenced by every stream)."""

from __future__ import annotations

import threading

from app_fixtures import *  # noqa: F403
from app_fixtures import MINIMAL_RUN, FakeExecutor, ingest, read_sse, started, wait_for
from fastapi.testclient import TestClient

from app.broker import ALL
from app.sse import MESSAGES, message_adapter


def test_every_streamed_message_is_one_of_the_documented_models(
    client: TestClient, executor: FakeExecutor
) -> None:
    run_id = client.post("/api/runs", json=MINIMAL_RUN).json()["id"]
    token = started(executor, run_id).token
    studio = client.app.state.studio  # type: ignore[attr-defined]
    texts: dict[str, str] = {}

    def read(name: str, path: str) -> None:
        texts[name] = client.get(path).text

    readers = [
        threading.Thread(target=read, args=("run", f"/api/runs/{run_id}/stream")),
        threading.Thread(target=read, args=("all", f"/api/stream?follow={run_id}")),
    ]
    for reader in readers:
        reader.start()
    wait_for(lambda: studio.broker.subscribers(run_id) >= 1)
    wait_for(lambda: studio.broker.subscribers(ALL) >= 1)
    batch = {
        "seq": 0,
        "points": [{"step": 5, "metrics": {"latent/unique_latents": 2.0, "eval/return": 9.5}}],
        "progress": {"phase": "latent", "step": 5, "total": 10},
        "events": [{"kind": "info", "message": "hello from the worker"}],
    }
    assert ingest(client, run_id, token, batch).status_code == 200
    assert ingest(client, run_id, token, {"seq": 1, "result": {"status": "succeeded"}}).is_success
    executor.exit(run_id, 0)
    readers[0].join(30)  # the run's stream ends after its terminal status
    wait_for(lambda: studio.all_progress.waiting() == 0)
    studio.broker.close()  # ends the all-jobs stream
    readers[1].join(30)

    seen = set()
    for name in ("run", "all"):
        for event, data in read_sse(texts[name]):
            message = message_adapter.validate_python({"event": event, "data": data})
            assert message.published() == {"event": event, "data": data}, (name, event)
            seen.add(event)
    assert {"hello", "metrics", "progress", "event", "status", "end"} <= seen


def test_the_openapi_schema_documents_the_sse_messages(client: TestClient) -> None:
    schema = client.get("/openapi.json").json()
    components = schema["components"]["schemas"]
    union = components["SseMessage"]
    assert {ref["$ref"].rsplit("/", 1)[1] for ref in union["oneOf"]} == {
        m.__name__ for m in MESSAGES
    }
    assert set(union["discriminator"]["mapping"]) == {
        "hello", "status", "metrics", "progress", "event", "end", "resync"
    }  # fmt: skip
    for message in MESSAGES:  # each message's data is described, not a bare object
        assert "data" in components[message.__name__]["properties"], message.__name__
    for path in ("/api/stream", "/api/runs/{run_id}/stream"):
        content = schema["paths"][path]["get"]["responses"]["200"]["content"]
        assert content["text/event-stream"]["schema"] == {"$ref": "#/components/schemas/SseMessage"}
