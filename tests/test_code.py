"""The code checked as a whole: ruff with the rules of pyproject.toml over everything the project ships
and tests, and the documentation site built strict."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    p = subprocess.run([sys.executable, "-m", "ruff", "check", "eplab", "tests", "benchmarks", "docs"], check=False,
                       cwd=ROOT, capture_output=True, text=True)  # fmt: skip
    assert p.returncode == 0, p.stdout + p.stderr


@pytest.mark.slow
def test_the_documentation_site_builds_strict(tmp_path):
    # --strict turns every warning into a failure: a broken link or anchor, a page missing from
    # the nav, an API name mkdocstrings cannot find in eplab
    p = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                       check=False, cwd=ROOT, capture_output=True, text=True)  # fmt: skip
    assert p.returncode == 0, p.stdout + p.stderr
    catalogue = (tmp_path / "site" / "methods" / "index.html").read_text()
    from eplab.methods import METHODS

    assert all(f"<code>{name}</code>" in catalogue for name in METHODS)  # generated from the code
