"""Recipes: TOML files naming a study and every one of its parameters.

The shipped recipes live in the repository's top-level recipes/ and are packaged as
eplab/recipes, so both an editable and a normal install find them. A path to any .toml
file works as a recipe too.
"""

from __future__ import annotations

import difflib
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from eplab.arguments import shown
from eplab.errors import EplabError
from eplab.studies import STUDIES
from eplab.studies.base import Study, is_system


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


MAX_BYTES = 1 << 20  # a recipe file, and all of a run's --set and --grid text
MAX_DEPTH = 3  # nesting of a value: a list of [x, y] pairs is 2 deep
MAX_ITEMS = 100_000  # entries of one list value
MAX_POINTS = 1000  # a sweep's points, unless the user raises it (--max-points)


def checked_value(where: str, value: Any, depth: int = 0) -> Any:
    """value, if no deeper than MAX_DEPTH and no list in it longer than MAX_ITEMS."""
    if isinstance(value, (list, dict)):
        if depth >= MAX_DEPTH:
            raise EplabError(f"{where}: a value nested more than {MAX_DEPTH} deep")
        if len(value) > MAX_ITEMS:
            raise EplabError(f"{where}: a list of {len(value)} entries, more than {MAX_ITEMS}")
        for v in value.values() if isinstance(value, dict) else value:
            checked_value(where, v, depth + 1)
    return value


def _toml(where: str, text: str) -> dict:
    """TOML text parsed, with its size and nesting bounded (tomllib recurses on nested arrays)."""
    if len(text) > MAX_BYTES:
        raise EplabError(f"{where}: {len(text)} characters, more than {MAX_BYTES}")
    try:
        return tomllib.loads(text)
    except RecursionError:
        raise EplabError(f"{where}: a value nested too deeply") from None


def load(name_or_path: str) -> Recipe:
    """A shipped recipe by name, or a recipe file by path (a name ending in .toml, or with a /)."""
    path = Path(name_or_path)
    if path.suffix != ".toml" and "/" not in name_or_path:
        known = available()
        if name_or_path not in known:
            near = difflib.get_close_matches(name_or_path, known, n=3)
            hint = f"did you mean {' or '.join(near)}? " if near else ""
            raise EplabError(f"unknown recipe {shown(name_or_path)}; {hint}`eplab list` shows all {len(known)} "
                             "(or give a path to a .toml file)")  # fmt: skip
        path = known[name_or_path]
    try:
        if path.is_file() and path.stat().st_size > MAX_BYTES:
            raise EplabError(f"{path}: {path.stat().st_size} bytes, more than a recipe's {MAX_BYTES}")
        data = _toml(str(path), path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise EplabError(f"{path}: malformed TOML: {shown(str(e))}") from None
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
    for key, value in {**parameters, **sweep}.items():
        checked_value(f"{path}: {shown(key)}", value)
    return Recipe(path.stem, path, STUDIES[study], title, parameters, sweep)


def parse_value(text: str, where: str = "--set") -> Any:
    """A --set value: a TOML value where it parses as one (1e-3, true, [1, 2]), else the string."""
    try:
        return checked_value(where, _toml(where, f"v = {text}")["v"])
    except tomllib.TOMLDecodeError:
        return text


def parse_grid(items: list[str]) -> dict[str, list]:
    """--grid key=v1,v2,... (or key=[v1, v2, ...] in TOML) as {key: [v1, v2, ...]}. A key given
    twice, or with no values, is refused: a grid's values are given once, together."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key or not text.strip():
            raise EplabError(f"--grid takes key=v1,v2,..., got {shown(item)}")
        if key in out:
            raise EplabError(f"--grid {key} is given twice: give all its values once, --grid {key}=v1,v2,...")
        value = parse_value(text.strip(), f"--grid {key}")
        values = value if isinstance(value, list) else [parse_value(v.strip(), f"--grid {key}") for v in text.split(",")]
        if not values:
            raise EplabError(f"--grid {key}=[] has no values")
        out[key] = values
    return out


def parse_assignments(items: list[str]) -> dict[str, Any]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise EplabError(f"--set takes key=value, got {shown(item)}")
        out[key.strip()] = parse_value(value.strip(), f"--set {shown(key.strip())}")
    return out


def resolve(recipe: Recipe, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The recipe's parameters with overrides applied, typed and checked; degree 0 -> N."""
    raw = {**recipe.parameters, **(overrides or {})}
    schema = recipe.study.parameters
    if "model" in raw and "model" in schema:  # which model decides which parameters apply: checked first
        schema["model"].coerce("model", raw["model"])
    model, other = ("system", "pendulum") if is_system(raw) else ("pendulum", "system")
    foreign = sorted(name for name in raw if name in schema and schema[name].belongs == other)
    if foreign:  # the elastic pendulum's own parameters mean nothing to another system, and back
        whose = "the elastic pendulum" if other == "pendulum" else "a system of `eplab models`"
        raise EplabError(f"{shown(foreign[0])} is a parameter of {whose}; model = {shown(raw.get('model'))} has none")
    schema = {name: p for name, p in schema.items() if p.belongs in ("any", model)}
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
