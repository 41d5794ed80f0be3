"""Recipes: TOML files naming a study and every one of its parameters.

The shipped recipes live in the repository's top-level recipes/ and are packaged as
eplab/recipes, so both an editable and a normal install find them. A path to any .toml
file works as a recipe too.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from eplab.arguments import shown
from eplab.errors import EplabError
from eplab.studies import STUDIES
from eplab.studies.base import Study


def recipe_dir() -> Path:
    packaged = Path(__file__).parent / "recipes"
    return packaged if packaged.is_dir() else Path(__file__).parent.parent / "recipes"


def available() -> dict[str, Path]:
    return {p.stem: p for p in sorted(recipe_dir().glob("*.toml"))}


TOP_LEVEL = {"study", "title", "parameters", "sweep"}


@dataclass(frozen=True)
class Recipe:
    name: str
    path: Path
    study: Study
    title: str
    parameters: dict[str, Any]
    sweep: dict[str, list] = field(default_factory=dict)  # its default grid for `eplab sweep`


def load(name_or_path: str) -> Recipe:
    """A shipped recipe by name, or a recipe file by path (a name ending in .toml, or with a /)."""
    path = Path(name_or_path)
    if path.suffix != ".toml" and "/" not in name_or_path:
        known = available()
        if name_or_path not in known:
            raise EplabError(f"unknown recipe {shown(name_or_path)}; known: {', '.join(known)} (or a path to a .toml file)")
        path = known[name_or_path]
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise EplabError(f"{path}: malformed TOML: {e}") from None
    except UnicodeDecodeError:
        raise EplabError(f"{path}: not a recipe (not UTF-8 text)") from None
    except IsADirectoryError:
        raise EplabError(f"{path}: a directory, not a recipe file") from None
    except OSError as e:
        raise EplabError(f"{path}: cannot read: {e.strerror}") from None
    unknown = sorted(set(data) - TOP_LEVEL)
    if unknown:
        raise EplabError(f"{path}: unknown key {shown(unknown[0])}; a recipe has {', '.join(sorted(TOP_LEVEL))}")
    study = data.get("study")
    if not isinstance(study, str) or study not in STUDIES:
        raise EplabError(f"{path}: 'study' must be one of {', '.join(STUDIES)}, got {shown(study)}")
    title = data.get("title", path.stem)
    if not isinstance(title, str):
        raise EplabError(f"{path}: 'title' must be a string, got {shown(title)}")
    parameters = data.get("parameters", {})
    if not isinstance(parameters, dict):
        raise EplabError(f"{path}: [parameters] must be a table")
    sweep = data.get("sweep", {})
    if not isinstance(sweep, dict) or not all(isinstance(v, list) and v for v in sweep.values()):
        raise EplabError(f"{path}: [sweep] must be a table of non-empty lists, one per swept parameter")
    return Recipe(path.stem, path, STUDIES[study], title, parameters, sweep)


def parse_value(text: str) -> Any:
    """A --set value: a TOML value where it parses as one (1e-3, true, [1, 2]), else the string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_grid(items: list[str]) -> dict[str, list]:
    """--grid key=v1,v2,... (or key=[v1, v2, ...] in TOML) as {key: [v1, v2, ...]}."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip() or not text.strip():
            raise EplabError(f"--grid takes key=v1,v2,..., got {shown(item)}")
        value = parse_value(text.strip())
        out[key.strip()] = value if isinstance(value, list) else [parse_value(v.strip()) for v in text.split(",")]
    return out


def parse_assignments(items: list[str]) -> dict[str, Any]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise EplabError(f"--set takes key=value, got {shown(item)}")
        out[key.strip()] = parse_value(value.strip())
    return out


def resolve(recipe: Recipe, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The recipe's parameters with overrides applied, typed and checked; degree 0 -> N."""
    schema = recipe.study.parameters
    raw = {**recipe.parameters, **(overrides or {})}
    unknown = sorted(set(raw) - set(schema))
    if unknown:
        raise EplabError(
            f"unknown parameter {shown(unknown[0])} for study {recipe.study.name}; known: {', '.join(schema)}"
        )
    missing = sorted(set(schema) - set(raw))
    if missing:
        raise EplabError(f"{recipe.path}: parameter {shown(missing[0])} is not set")
    params = {name: schema[name].coerce(name, raw[name]) for name in schema}
    return recipe.study.resolve(params)
