"""The configuration of an evaluation run, from four layers, each overriding the one before:
the defaults, a named preset (`--preset NAME`: evaluation/presets/<kind>/NAME.toml, shipped in the
repo), a TOML file (`--config FILE`), and the command line (its options, then `--set KEY=VALUE`).

Files are flat TOML tables whose keys are the fields of the run's options (`NavEvalOptions`,
`EvalOptions`); a value of `--set` is read as TOML (`--set threshold=0.3`, `--set retry='"best-r"'`
or `--set retry=best-r`: a bare word is a string). An unknown key or a bad value is a one-line
error naming where it came from.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from kg_schema.errors import BadInput

PRESETS_DIR = Path(__file__).resolve().parent / "presets"
M = TypeVar("M", bound=BaseModel)


def preset_names(kind: str) -> list[str]:
    """The presets shipped for `kind` (`nav`, `plan`)."""
    return sorted(p.stem for p in (PRESETS_DIR / kind).glob("*.toml"))


def preset_path(kind: str, name: str) -> Path:
    path = PRESETS_DIR / kind / f"{name}.toml"
    if not path.is_file():
        raise BadInput(f"no {kind} preset {name!r}; the presets are: {', '.join(preset_names(kind))}")
    return path


def read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError as exc:
        raise BadInput(f"{path}: no such config file") from exc
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise BadInput(f"{path}: not a readable TOML file: {exc}") from exc
    nested = [k for k, v in data.items() if isinstance(v, dict)]
    if nested:
        raise BadInput(f"{path}: keys are the run's options at the top level; found table(s) {', '.join(nested)}")
    return data


def parse_sets(sets: Iterable[str]) -> dict[str, Any]:
    """`KEY=VALUE` pairs, each VALUE read as TOML (a bare word as a string)."""
    out: dict[str, Any] = {}
    for item in sets:
        key, sep, raw = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            raise BadInput(f"--set {item!r}: expected KEY=VALUE")
        try:
            out[key] = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = raw.strip()
    return out


def build(model: type[M], kind: str, base: Mapping[str, Any], *, preset: str | None = None,
          config: Path | None = None, given: Mapping[str, Any] | None = None,
          sets: Iterable[str] = ()) -> M:
    """The run's options from the layers (see the module docstring); `base` are the values the
    command always passes (paths, names), `given` the options set on the command line."""
    layers: list[tuple[str, Mapping[str, Any]]] = [("the command", base)]
    if preset is not None:
        layers.append((f"preset {preset}", read_toml(preset_path(kind, preset))))
    if config is not None:
        layers.append((str(config), read_toml(config)))
    layers += [("the command line", given or {}), ("--set", parse_sets(sets))]
    values: dict[str, Any] = {}
    source: dict[str, str] = {}
    for name, layer in layers:
        for key, value in layer.items():
            values[key], source[key] = value, name
    try:
        return model(**values)
    except ValidationError as exc:
        problems = []
        for e in exc.errors():
            key = str(e["loc"][0]) if e["loc"] else "?"
            origin = source.get(key, "the defaults")
            what = "unknown option" if e["type"] == "extra_forbidden" else e["msg"]
            problems.append(f"{key} (from {origin}): {what}")
        raise BadInput("invalid run configuration: " + "; ".join(problems)) from exc
