"""The server pieces the dashboard needs: gzip (never on SSE), a cached precompressed
plotly.js, the analyses' own lane, run names and tags, and a dry-run validation."""

from __future__ import annotations

import gzip
import re
import shutil
from pathlib import Path

from app_fixtures import *  # noqa: F403
from app_fixtures import MINIMAL_RUN, FakeExecutor, ingest, make_settings, started, wait_for
from fastapi.testclient import TestClient

from app.main import create_app

STATIC = Path(__file__).resolve().parents[1] / "static"


def test_json_and_static_files_are_gzipped(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, static_dir=STATIC)
    with TestClient(create_app(settings, FakeExecutor())) as client:
        # given enough runs for a list of more than a kilobyte
        for seed in range(4):
            client.post("/api/runs", json={**MINIMAL_RUN, "seed": seed})
        # when the list and a dashboard module are read with gzip accepted
        listing = client.get("/api/runs", headers={"Accept-Encoding": "gzip"})
        module = client.get("/js/run.js", headers={"Accept-Encoding": "gzip"})
        # then both come compressed, and plain for a client that does not accept gzip
        assert listing.headers["content-encoding"] == "gzip"
        assert module.headers["content-encoding"] == "gzip"
        plain = client.get("/api/runs", headers={"Accept-Encoding": "identity"})
        assert "content-encoding" not in plain.headers
        assert plain.json()["total"] == 4


def test_event_stream_is_never_compressed(client: TestClient) -> None:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    url = f"/api/runs/{run['id']}/stream"
    with client.stream("GET", url, headers={"Accept-Encoding": "gzip"}) as resp:
        assert resp.headers["content-type"].startswith("text/event-stream")
        assert "content-encoding" not in resp.headers
        first = next(resp.iter_lines())
        assert first.startswith(("event:", ":", "retry:", "id:"))


def test_plotly_is_precompressed_and_cached(client: TestClient) -> None:
    resp = client.get("/vendor/plotly.min.js", headers={"Accept-Encoding": "gzip, br"})
    assert resp.status_code == 200
    assert resp.headers["content-encoding"] == "gzip"
    assert "max-age" in resp.headers["cache-control"]
    # httpx decodes the body: the script itself, about 4.8 MB, sent as about 1.5 MB
    assert len(resp.content) > 3_000_000
    assert int(resp.headers["content-length"]) < len(resp.content) / 2
    assert gzip.decompress(gzip.compress(resp.content[:100])) == resp.content[:100]
    again = client.get("/vendor/plotly.min.js", headers={"If-None-Match": resp.headers["etag"]})
    assert again.status_code == 304


def test_analyses_never_wait_behind_runs(tmp_path: Path) -> None:
    executor = FakeExecutor()
    settings = make_settings(tmp_path, max_workers=1, max_analysis_workers=1)
    with TestClient(create_app(settings, executor)) as client:
        # given one run slot taken and a second run queued
        runs = [client.post("/api/runs", json={**MINIMAL_RUN, "seed": i}).json() for i in (0, 1)]
        wait_for(lambda: executor.running() == [runs[0]["id"]])
        # when an analysis is submitted
        job = client.post("/api/analyses", json={"recording": {"env": "CartPole-v1"}}).json()
        # then it starts at once in its own lane, and the queued run still waits for its slot
        wait_for(lambda: executor.running() == [runs[0]["id"], job["id"]])
        assert client.get(f"/api/runs/{runs[1]['id']}").json()["status"] == "queued"
        # and a second analysis waits for the analysis slot, not for the runs
        second = client.post("/api/analyses", json={"recording": {"env": "CartPole-v1"}}).json()
        executor.exit(job["id"], 0)
        wait_for(lambda: second["id"] in executor.running())
        assert client.get(f"/api/runs/{runs[1]['id']}").json()["status"] == "queued"


def test_runs_take_names_and_tags(client: TestClient) -> None:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    assert run["tags"] == []
    resp = client.patch(
        f"/api/runs/{run['id']}", json={"name": "baseline", "tags": ["paper", " det ", "paper"]}
    )
    assert resp.status_code == 200, resp.text
    assert resp.json()["name"] == "baseline" and resp.json()["tags"] == ["paper", "det"]
    # omitted fields stay; an empty name clears it
    kept = client.patch(f"/api/runs/{run['id']}", json={"name": ""}).json()
    assert kept["name"] is None and kept["tags"] == ["paper", "det"]
    assert client.get("/api/runs").json()["items"][0]["tags"] == ["paper", "det"]
    bad = client.patch(f"/api/runs/{run['id']}", json={"tags": [""]})
    assert bad.status_code == 422
    assert client.patch("/api/runs/999", json={"name": "x"}).status_code == 404


def test_validate_reports_every_field_error_and_starts_nothing(client: TestClient) -> None:
    body = {**MINIMAL_RUN, "latents": 1, "latent": {"epochs": -1}}
    resp = client.post("/api/runs/validate", json=body)
    assert resp.status_code == 422
    locs = {tuple(d["loc"][1:]) for d in resp.json()["detail"]}
    assert ("latents",) in {loc[:1] for loc in locs} and ("latent", "epochs") in locs
    ok = client.post("/api/runs/validate", json=MINIMAL_RUN)
    assert ok.status_code == 200 and ok.json()["config"]["latent"]["epochs"] > 0
    assert client.get("/api/runs").json()["total"] == 0


def test_metrics_digits_round_values_for_display(
    client: TestClient, executor: FakeExecutor
) -> None:
    run = client.post("/api/runs", json=MINIMAL_RUN).json()
    spec = started(executor, run["id"])
    batch = {"seq": 0, "points": [{"step": 1, "metrics": {"latent/loss_min": 0.123456789123}}]}
    assert ingest(client, run["id"], spec.token, batch).status_code == 200
    url = f"/api/runs/{run['id']}/metrics"
    full = client.get(url).json()["series"]["latent/loss_min"]
    short = client.get(url, params={"digits": 6}).json()["series"]["latent/loss_min"]
    assert full["values"] == [0.123456789123]
    assert short["values"] == [0.123457]


# ----------------------------------------------------------------------------- issue 29 (1)

_REF = re.compile(r'(?:src|href)="(/[^"]+)"')
_IMPORT = re.compile(r'(?:import|export)\s[^;]*?from\s+"(\./[^"]+)"|import\("(\./[^"]+)"\)')


def _page_refs(html: str) -> list[str]:
    return [r for r in _REF.findall(html) if not r.startswith("/docs")]


def test_dashboard_files_are_versioned_and_cached_for_good(tmp_path: Path) -> None:
    # issue 29 (1): 34 modules without Cache-Control were revalidated on every visit
    settings = make_settings(tmp_path, static_dir=STATIC)
    with TestClient(create_app(settings, FakeExecutor())) as client:
        page = client.get("/", headers={"Accept-Encoding": "gzip"})
        assert page.status_code == 200 and page.headers["cache-control"] == "no-cache"
        assert client.get("/", headers={"If-None-Match": page.headers["etag"]}).status_code == 304
        refs = _page_refs(page.text)
        # every file the page names lives under one version, the modules all preloaded
        versions = {m.group(1) for r in refs if (m := re.match(r"/assets/([0-9a-f]{8,})/", r))}
        assert len(versions) == 1 and len(refs) >= 3, refs
        assert all(r.startswith("/assets/") for r in refs), refs
        base = f"/assets/{versions.pop()}"
        modules = sorted(p.relative_to(STATIC).as_posix() for p in (STATIC / "js").glob("*.js"))
        preloaded = re.findall(r'<link rel="modulepreload" href="([^"]+)"', page.text)
        assert sorted(preloaded) == [f"{base}/{m}" for m in modules]
        # each of them, and every file a module imports, is immutable for a year and gzipped
        wanted = set(refs)
        for module in modules:
            for a, b in _IMPORT.findall((STATIC / module).read_text()):
                wanted.add(f"{base}/js/{(a or b).removeprefix('./')}")
        assert f"{base}/js/colors.json" in wanted
        for url in sorted(wanted):
            resp = client.get(url, headers={"Accept-Encoding": "gzip"})
            assert resp.status_code == 200, url
            assert "immutable" in resp.headers["cache-control"], url
            assert "max-age=31536000" in resp.headers["cache-control"], url
            if len(resp.content) > 2048:
                assert resp.headers.get("content-encoding") == "gzip", url
        # plotly.js is the installed package's, never a CDN's
        from app.api.system import plotly_js

        plotly = plotly_js()
        assert plotly is not None and f"{base}/vendor/plotly.min.js" in refs
        assert client.get(f"{base}/vendor/plotly.min.js").content == plotly.read_bytes()
        assert not re.search(r'(?:src|href)="(?:https?:)?//', page.text)  # nothing elsewhere


def test_a_changed_dashboard_file_gets_a_new_version(tmp_path: Path) -> None:
    static = tmp_path / "static"
    shutil.copytree(STATIC, static)
    settings = make_settings(tmp_path, static_dir=static)
    with TestClient(create_app(settings, FakeExecutor())) as client:
        first = re.search(r"/assets/(\w+)/js/app.js", client.get("/").text)
        assert first is not None
        module = static / "js" / "format.js"
        module.write_text(module.read_text() + "\n// changed\n")
        second = re.search(r"/assets/(\w+)/js/app.js", client.get("/").text)
        assert second is not None and second.group(1) != first.group(1)
        new = client.get(f"/assets/{second.group(1)}/js/format.js")
        assert new.text.endswith("// changed\n") and "immutable" in new.headers["cache-control"]
        # a page opened before the change still finds its own version's files
        old = client.get(f"/assets/{first.group(1)}/js/format.js")
        assert old.status_code == 200 and not old.text.endswith("// changed\n")
        assert client.get("/assets/0000000000000000/js/format.js").headers["cache-control"] == (
            "no-cache"
        )
        assert client.get(f"/assets/{second.group(1)}/js/nope.js").status_code == 404
