"""Dependencies point one way: the library never pulls in the service."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ILPO = Path(__file__).resolve().parents[1] / "ilpo"
SERVICE_MODULES = ("fastapi", "sqlmodel", "starlette", "uvicorn", "sqlalchemy", "app")


def test_importing_every_ilpo_module_loads_no_service_module() -> None:
    modules = sorted(
        ".".join(p.relative_to(ILPO.parent).with_suffix("").parts)
        for p in ILPO.rglob("*.py")
        if p.name != "__main__.py"
    )
    code = (
        "import importlib, sys\n"
        f"for m in {modules!r}: importlib.import_module(m.removesuffix('.__init__'))\n"
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {SERVICE_MODULES!r})\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_no_ilpo_source_imports_the_service_layer() -> None:
    pattern = re.compile(r"^\s*(from|import)\s+(fastapi|sqlmodel|starlette|uvicorn|app)\b", re.M)
    offenders = [str(p) for p in ILPO.rglob("*.py") if pattern.search(p.read_text())]
    assert offenders == []


def test_config_and_envs_import_without_torch() -> None:
    # The service validates run configs in its own process, which must stay free of torch.
    code = "import sys, ilpo.config, ilpo.envs, ilpo.data; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_expert_catalog_imports_without_torch() -> None:
    code = "import sys, ilpo.experts; ilpo.experts.shipped_experts(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
