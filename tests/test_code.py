"""The code's own lint: ruff, with the rules of pyproject.toml, over everything the project ships and tests."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    p = subprocess.run([sys.executable, "-m", "ruff", "check", "eplab", "tests", "benchmarks", "docs"], check=False,
                       cwd=ROOT, capture_output=True, text=True)  # fmt: skip
    assert p.returncode == 0, p.stdout + p.stderr
