"""Optional services (Ray, PostgreSQL): their tests skip where they are missing, except under
scripts/test.sh, which installs them: there a missing one is a failure, not a skip."""

from __future__ import annotations

from pathlib import Path

import pytest
from app_fixtures import REQUIRE_SERVICES_ENV, missing_service


def test_a_missing_service_skips_alone_and_fails_where_the_test_script_installs_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv(REQUIRE_SERVICES_ENV, raising=False)
    with pytest.raises(pytest.skip.Exception, match="no PostgreSQL"):
        missing_service("no PostgreSQL server")
    monkeypatch.setenv(REQUIRE_SERVICES_ENV, "1")
    with pytest.raises(pytest.fail.Exception, match=r"no PostgreSQL server .*scripts/test\.sh"):
        missing_service("no PostgreSQL server")
    script = (Path(__file__).parents[1] / "scripts" / "test.sh").read_text()
    assert f"export {REQUIRE_SERVICES_ENV}=1" in script
