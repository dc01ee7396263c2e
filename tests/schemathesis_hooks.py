"""What the OpenAPI document cannot say, excused by name: schemathesis hooks of
tests/test_app_schemathesis.py (loaded through ``SCHEMATHESIS_HOOKS``).

The document states every rule JSON Schema can express: enums, ranges, patterns of the text
forms, exactly-one-of pairs, the run config's rules between fields (``if``/``then`` built
from the tables its validators read). Two kinds of answers remain that a fuzzer would call
non-conforming, and ``filter_failure`` drops exactly those, nothing else:

- ``positive_data_acceptance`` (a request valid by the document answered 422): excused only
  when *every* error of the 422 is one of its operation's ``RUN_TIME`` rules below: a check
  that depends on the server's state or its installation (is that environment registered,
  does that file exist, is the job an analysis), or on values JSON Schema cannot relate (a
  latent code below the batch's |Z|, the size of a sweep's expansion). Any other 422 (the
  document looser than the validation) still fails the run.
- ``negative_data_rejection`` (a request invalid by the document accepted): excused only for
  the text forms every number field accepts (``"5000"`` for 5000: the dashboard's sweep
  form sends its fields as text, docs/api.md), i.e. when every mutation of the case turned a
  value into a string and the value sent is a decimal number; and for a query parameter of
  free text (``FREE_TEXT_QUERY``) "mutated" into a boolean, number or null: on the wire that
  is the text ``true``, ``1`` or empty, which a metric key may be.
"""

from __future__ import annotations

import json
import os
import re
from typing import Any

try:
    import schemathesis
except ImportError:  # the test module reads EXCUSED_LOG; it skips without schemathesis
    schemathesis = None  # type: ignore[assignment]

ENV = (r"^body(\.recording)?\.env$", "")
"""An environment id: any string to the document, the Gymnasium registry decides (registered,
discrete actions, vector or a studio image environment)."""
DATASET = (r"^body\.dataset$", "")
"""A dataset path: whether that file is in the data directory and fits the environment."""

RUN_TIME: dict[str, list[tuple[str, str]]] = {
    "POST /api/runs": [ENV, DATASET],
    "POST /api/runs/validate": [ENV, DATASET],
    "POST /api/sweeps": [
        ENV,
        (r"^body$", r"^Value error, run\."),  # the overrides, validated as each member's run
        (r"^body(\.run)?$", r"outside the data directory|not a file in the data directory"),
        (r"^body$", r"has no shipped expert"),  # an environment the registry decides
        (r"^body$", r"groups and \d+ members: at most"),  # the expansion's size
        (r"^body\.experts$", r"an expert is listed twice"),  # the same label, two spellings
        (r"^body\.seeds$", r"a seed is listed twice"),  # a text list's items (no pattern)
    ],
    "POST /api/analyses": [
        ENV,
        (r"^body\.dataset_id$", r"dataset \d+ not found"),
        (r"^body\.config(\..*)?$", r""),  # the analysis entry point's own options model
    ],
    "POST /api/datasets": [
        (r"^body$", r""),  # the upload's bytes: an .npz archive the document cannot describe
        (r"^query\.env$", r""),  # the env it is checked against (the registry decides)
    ],
    "POST /api/ingest/{job_id}": [
        (r"^body\.latents$", r""),  # codes below n_latents, probs of |Z| columns, ...
        (r"^body$", r"result is not a run summary"),  # the job is a run, not an analysis
        (r"^body$", r"may have at most \d+ series"),  # the job's series so far
    ],
    "GET /api/runs": [(r"^query\.ids$", r"at most \d+ ids")],  # distinct ids over the values
}


def _errors(body: str) -> list[dict[str, Any]] | None:
    try:
        detail = json.loads(body)["detail"]
    except (ValueError, KeyError, TypeError):
        return None
    return detail if isinstance(detail, list) else None


def excused_422(operation: str, body: str) -> bool:
    """Whether every error of this 422 reply is one of the operation's run-time rules."""
    rules = RUN_TIME.get(operation, [])
    errors = _errors(body)
    if not rules or not errors:
        return False

    def known(error: dict[str, Any]) -> bool:
        loc = ".".join(str(part) for part in error.get("loc", []))
        msg = str(error.get("msg", ""))
        return any(re.search(at, loc) and re.search(why, msg) for at, why in rules)

    return all(known(error) for error in errors)


DECIMAL = re.compile(r"^\s*[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?\s*$")


def _at(value: Any, path: tuple[Any, ...]) -> Any:
    """The value at ``path`` (keys and indexes) in a request body; None where there is none."""
    for step in path:
        listed = isinstance(value, list) and isinstance(step, int) and step < len(value)
        if not (listed or (isinstance(value, dict) and step in value)):
            return None
        value = value[step]
    return value


def decimal_text_only(case: Any) -> bool:
    """Whether every mutation of a negative case put a decimal string where a number was."""
    data = getattr(getattr(getattr(case, "meta", None), "phase", None), "data", None)
    mutations = getattr(data, "mutations", None) or ()
    if not mutations:
        return False
    for mutation in mutations:
        if mutation.new_value != "string" or not {"integer", "number"} & set(
            str(mutation.original_value).split(" | ")
        ):
            return False
        value = _at(case.body, tuple(mutation.path))
        if not isinstance(value, str) or not DECIMAL.match(value):
            return False
    return True


FREE_TEXT_QUERY = {"keys"}
"""Query parameters whose values are any text (metric keys and globs)."""


def free_text_query_only(case: Any) -> bool:
    """Whether every mutation of a negative case retyped a free-text query parameter."""
    data = getattr(getattr(getattr(case, "meta", None), "phase", None), "data", None)
    mutations = getattr(data, "mutations", None) or ()
    return bool(mutations) and all(
        getattr(m.parameter_location, "value", None) == "query" and m.parameter in FREE_TEXT_QUERY
        for m in mutations
    )


EXCUSED_LOG = "ILPO_SCHEMATHESIS_EXCUSED"
"""A file each excused failure is appended to (one JSON line), for the test's summary."""


def _excused(kind: str, case: Any, why: str) -> bool:
    log = os.environ.get(EXCUSED_LOG)
    if log:
        with open(log, "a", encoding="utf-8") as out:
            out.write(json.dumps({"check": kind, "operation": case.operation.label, "why": why}))
            out.write("\n")
    return False


def filter_failure(context: Any, failure: Any, case: Any, response: Any) -> bool:
    """False (drop the failure) only for the cases the module's docstring names."""
    kind = type(failure).__name__
    positive = kind == "RejectedPositiveData" and response.status_code == 422
    if positive and excused_422(case.operation.label, response.text):
        errors = _errors(response.text) or [{}]
        loc = [str(part) for part in errors[0].get("loc", [])]
        where = ".".join(loc[:2] if loc[1:2] == ["config"] else loc)  # not the fuzzed keys
        return _excused(kind, case, f"run-time check at {where}")
    if kind == "AcceptedNegativeData":
        if decimal_text_only(case):
            return _excused(kind, case, "a number as decimal text")
        if free_text_query_only(case):
            return _excused(kind, case, "free-text query value")
    return True


if schemathesis is not None:
    schemathesis.hook(filter_failure)
