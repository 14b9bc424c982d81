"""The files a released package has, and the versions they name, agree with each other."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import tomllib

import daor

ROOT = Path(__file__).resolve().parents[1]


def project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_the_torch_floor_is_the_release_ci_tests() -> None:
    floor = next(d for d in project()["dependencies"] if d.startswith("torch"))
    pinned = re.search(r"pip install -q torch==(\d+\.\d+)", (ROOT / ".ci" / "run").read_text())
    assert pinned is not None and floor == f"torch>={pinned.group(1)}"


def test_one_version_in_the_package_the_cli_the_changelog_and_the_citation() -> None:
    version = project()["version"]
    assert daor.__version__ == version
    out = subprocess.run([sys.executable, "-m", "daor.cli", "--version"], capture_output=True,
                         text=True, check=True).stdout
    assert out.strip() == f"daor {version}"
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert re.search(rf"^## {re.escape(version)}\b", changelog, re.MULTILINE)
    citation = (ROOT / "CITATION.cff").read_text()
    assert re.search(rf"^version: {re.escape(version)}$", citation, re.MULTILINE)
    assert "arXiv:1512.05484" in citation and "preferred-citation:" in citation


def test_contributing_names_commands_that_exist() -> None:
    text = (ROOT / "CONTRIBUTING.md").read_text()
    for path in re.findall(r"`((?:daor|tests|benchmarks|docs)/[\w/.-]+\.(?:py|md))`", text):
        assert (ROOT / path).exists(), path
