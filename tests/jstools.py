"""The project's npm tools (package.json) for tests: skipped with a reason where missing."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from conftest import ROOT

NODE_MODULES = ROOT / "node_modules"


def node() -> str:
    """The ``node`` executable, or skip."""
    found = shutil.which("node")
    if found is None:
        pytest.skip("node is not installed (CI installs it: see .ci/run)")
    return found


def require_package(name: str) -> Path:
    """``node_modules/NAME``, or skip saying how to install it."""
    path = NODE_MODULES / name
    if not (path / "package.json").is_file():
        pytest.skip(f"npm package {name} missing: run 'npm ci' in {ROOT} (see .ci/run)")
    return path


def validate_gltf(*paths: Path) -> list[dict]:
    """The Khronos glTF validator's report on each file (``js/validate-gltf.mjs``)."""
    exe = node()
    require_package("gltf-validator")
    run = subprocess.run([exe, str(ROOT / "js" / "validate-gltf.mjs"), *map(str, paths)],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, f"validator failed: {run.stderr}"
    return json.loads(run.stdout)


def describe(report: dict) -> str:
    """The validator's messages of a report, one a line, for assertion messages."""
    return "\n".join(f"{m['severity']} {m['code']} {m.get('pointer', '')}: {m['message']}"
                     for m in report["issues"]["messages"])
