"""The OpenAPI document says what the validation accepts (issue 30 item 14): the patterns of
the text forms agree with the parsers that read them, the rules between a run config's fields
are in its schema, booleans are no numbers, and the document's bounds are the models' own.
Fast and in-process; tests/test_app_schemathesis.py fuzzes a real server against the same
document."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from app_fixtures import make_settings
from fastapi import HTTPException
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from app.api.jobs import ID_LIST, MAX_IDS, STATUS_LIST, parse_ids, parse_statuses
from app.main import create_app
from app.models import AnalysisCreate, ExternalRunCreate, JobStatus
from app.wire import IngestBatch
from ilpo.config import LATENTS_TEXT, RunConfig
from ilpo.sweeps.config import SEEDS_COUNT_TEXT, SEEDS_LIST_TEXT, SweepConfig


@pytest.fixture(scope="module")
def document(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("openapi")
    return create_app(make_settings(Path(tmp))).openapi()


def _accepts(parse: Any, value: str) -> bool:
    try:
        parse([value])
    except HTTPException:
        return False
    return True


ID_TEXT = st.text(alphabet="0123456789, x-+", max_size=30) | st.sampled_from(
    ["1", "9223372036854775807", "9223372036854775808", "007", " 1 , 2 ", "1,,2", ",", ""]
)
STATUS_TEXT = st.lists(
    st.sampled_from([*JobStatus, "", " ", "Running", "x", ",", " running "]), max_size=4
).map("".join)


@settings(max_examples=300, deadline=None)
@given(ID_TEXT)
def test_the_ids_pattern_is_what_parse_ids_accepts(value: str) -> None:
    assert (re.fullmatch(ID_LIST, value) is not None) == _accepts(parse_ids, value), value


@settings(max_examples=300, deadline=None)
@given(STATUS_TEXT)
def test_the_status_pattern_is_what_parse_statuses_accepts(value: str) -> None:
    assert (re.fullmatch(STATUS_LIST, value) is not None) == _accepts(parse_statuses, value)


def test_more_ids_than_the_limit_are_refused_across_values() -> None:
    """The one rule of ``ids=`` the document cannot state: distinct ids over all values."""
    half = ",".join(str(i) for i in range(1, MAX_IDS // 2 + 2))
    other = ",".join(str(i) for i in range(MAX_IDS, MAX_IDS + MAX_IDS // 2))
    with pytest.raises(HTTPException, match="at most"):
        parse_ids([half, other])
    assert parse_ids([half, half]) == list(range(1, MAX_IDS // 2 + 2))


def _valid(model: Any, value: dict[str, Any]) -> bool:
    try:
        model.model_validate(value)
    except ValidationError:
        return False
    return True


@settings(max_examples=300, deadline=None)
@given(
    st.text(alphabet="0123456789aAuUtToOpPeErRnNdDfFlL ,.-", max_size=9)
    | st.sampled_from(["auto", " PAPER ", "none", "Default", "", "1", "2", "256", "257", "007"])
)
def test_the_latents_text_pattern_is_what_the_config_accepts(value: str) -> None:
    number = value.strip(" ")
    in_range = number.isascii() and number.isdigit() and 2 <= int(number) <= 256
    stated = re.fullmatch(LATENTS_TEXT, value) is not None
    assert stated == _valid(RunConfig, {"latents": value}), value
    assert stated or not in_range, value


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet="0123456789, x", max_size=14))
def test_the_seeds_text_patterns_are_what_a_sweep_accepts(value: str) -> None:
    listed = re.fullmatch(SEEDS_LIST_TEXT, value)
    stated = re.fullmatch(SEEDS_COUNT_TEXT, value) is not None or listed is not None
    parts = [p.strip(" ") for p in value.split(",")]
    repeated = listed is not None and len(set(parts)) != len(parts)  # the one rule left out
    assert (stated and not repeated) == _valid(SweepConfig, {"seeds": value}), value


RUN_CASES: list[dict[str, Any]] = [
    {"noise": "paper"},
    {"noise": "paper", "env": "MountainCar-v0"},
    {"noise": "paper", "env": "Acrobot-v1"},
    {"observation": "expert"},
    {"observation": "expert", "env": "MountainCar-v0"},
    {"observation": "standardized", "env": "ilpo/PongPixels-v0"},
    {"observation": "standardized", "env": "ilpo/Pong-v0"},
    {"prior_features": "no-binary", "env": "ilpo/WimblepongPixels-v0"},
    {"prior_features": "standardized"},
    {"latents": "paper", "env": "ilpo/Wimblepong-v0"},
    {"latents": " Paper", "env": "ilpo/Wimblepong-v0"},
    {"latents": "paper", "env": "ilpo/Pong-v0", "expert": "noisy"},
    {"latents": "paper"},
    {"latents": 1},
    {"latents": 300},
    {"latents": "12"},
    {"latents": True},
    {"seed": True},
    {"dataset": " \t"},
]


@pytest.mark.parametrize(
    "config", RUN_CASES, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items())
)
def test_the_run_schema_states_the_rules_between_its_fields(config: dict[str, Any]) -> None:
    """What the model refuses for a rule between fields (an environment and its noise,
    observation space, prior features or Table 2's |Z|), the JSON schema refuses too."""
    stated = jsonschema.Draft202012Validator(RunConfig.model_json_schema()).is_valid(config)
    assert stated == _valid(RunConfig, config), config


@pytest.mark.parametrize(
    ("model", "value"),
    [
        (RunConfig, {"latent": {"epochs": True}}),
        (RunConfig, {"remap": {"arn_hidden": [True, 32]}}),
        (RunConfig, {"noise": False}),
        (SweepConfig, {"seeds": [False]}),
        (SweepConfig, {"remaps": True}),
        (IngestBatch, {"progress": {"phase": "latent", "total": False}}),
        (IngestBatch, {"points": [{"step": True, "metrics": {}}]}),
        (IngestBatch, {"points": [{"step": 1, "metrics": {"a": True}}]}),
        (AnalysisCreate, {"dataset_id": True}),
        (ExternalRunCreate, {"name": "x", "config": {"collapse": False}}),
    ],
)
def test_booleans_are_not_numbers(model: Any, value: dict[str, Any]) -> None:
    """JSON's true is no 1 (pydantic's lax mode would take it): refused like the schema does."""
    if model is ExternalRunCreate:  # the server reads its config's collapse settings itself
        from app.service import Invalid, external_collapse

        with pytest.raises(Invalid):
            external_collapse(value["config"])
        return
    assert not _valid(model, value)


def _bounds(node: Any, path: str = "") -> list[tuple[str, Any]]:
    found: list[tuple[str, Any]] = []
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
                found.append((f"{path}/{key}", value))
            found.extend(_bounds(value, f"{path}/{key}"))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            found.extend(_bounds(value, f"{path}/{i}"))
    return found


def test_the_document_holds_the_models_exact_bounds(document: dict[str, Any]) -> None:
    """A 64-bit bound written as a float is 2**63, one more than the database holds (FastAPI's
    OpenAPI model keeps bounds as floats); and no ``ge``/``le`` (pydantic writes those when
    a validator comes between a number and its constraints) hides a bound from a client."""
    lossy = [(at, v) for at, v in _bounds(document) if isinstance(v, float) and abs(v) >= 2**53]
    assert not lossy, lossy
    text = str(document)
    assert "'ge':" not in text and "'le':" not in text and "'gt':" not in text
    dataset_id = document["components"]["schemas"]["AnalysisCreate"]["properties"]["dataset_id"]
    assert dataset_id["anyOf"][0]["maximum"] == 2**63 - 1


def test_exactly_one_of_dataset_id_and_recording(document: dict[str, Any]) -> None:
    schema = document["components"]["schemas"]["AnalysisCreate"]
    resolver = {"components": document["components"], **schema}
    validator = jsonschema.Draft202012Validator(resolver)
    recording = {"env": "CartPole-v1"}
    for body, ok in (
        ({"dataset_id": 3}, True),
        ({"recording": recording}, True),
        ({}, False),
        ({"dataset_id": 3, "recording": recording}, False),
        ({"dataset_id": None, "recording": None}, False),
    ):
        assert validator.is_valid(body) == ok, body
