"""The code checked as a whole: ruff with the rules of pyproject.toml over everything the project ships
and tests, and the documentation site built strict."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def imports_of(path: Path) -> set[str]:
    """The eplab modules a module imports anywhere in it (in functions too), except for type checking."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            node.body = []  # ast.walk has not entered it yet
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("eplab.")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("eplab"):
            found |= {f"{node.module}.{a.name}" for a in node.names} | ({node.module} - {"eplab"})
    return found


def test_no_module_imports_one_that_imports_it_back():
    # lazy imports count: a cycle through a function's import is still a cycle of layers
    modules = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): p
               for p in (ROOT / "eplab").rglob("*.py")}  # fmt: skip
    graph = {m: {d for d in imports_of(p) if d in modules and d != m} for m, p in modules.items()}
    cycles = []

    def visit(m, path):
        for d in graph[m]:
            if d in path:
                cycles.append(path[path.index(d):] + [d])
            elif d not in seen:
                seen.add(d)
                visit(d, path + [d])

    seen: set[str] = set()
    for m in sorted(graph):
        if m not in seen:
            seen.add(m)
            visit(m, [m])
    assert cycles == []


def test_computing_imports_neither_rerun_nor_matplotlib():
    # every study, the analysis and the API load without the recording and figure layers
    code = ("import sys, eplab, eplab.studies, eplab.analysis.chaos, eplab.analysis.continuation; "
            "print(sorted(m for m in ('rerun', 'matplotlib') if m in sys.modules))")  # fmt: skip
    p = subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, capture_output=True, text=True)
    assert p.stdout.strip() == "[]"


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
