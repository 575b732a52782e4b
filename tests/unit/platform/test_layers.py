"""Dependencies run one way (docs/architecture.md): every import of every module is read, lazy ones
inside functions included, and none may reach a layer above its own."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from kg_schema.paths import PROJECT_ROOT

# Bottom to top. A package may import its own layer's modules only within itself.
LAYERS: list[tuple[str, ...]] = [
    ("kg_schema",),
    ("services.web", "services.local_llm", "services.neo4j_local"),  # platform pieces the services share
    ("services.ingest",),
    ("services.kg_api",),
    ("services.planner",),
    ("services.agent", "services.mcp_server"),
    ("evaluation", "bench"),
    ("services.webapp",),  # the web page: over kg_api and the planner (HTTP), and eval's files
    ("cli",),
]
# A service reaches the one below it only through its HTTP contract (client and wire schemas).
CONTRACTS: dict[str, tuple[str, ...]] = {
    "services.kg_api": ("services.kg_api.client", "services.kg_api.schemas"),
    "services.planner": ("services.planner.client", "services.planner.schemas"),
}
# The services read the graph, never the datasets: what the planner knows comes from kg_api over
# HTTP, and kg_api and the agent know the graph's records only through kg_schema.
FORBIDDEN: dict[str, tuple[str, ...]] = {"services.planner": ("services.ingest",),
                                         "services.kg_api": ("services.ingest",),
                                         "services.agent": ("services.ingest",),
                                         "services.mcp_server": ("services.ingest",),
                                         "services.webapp": ("services.ingest",)}
SERVICES_ABOVE = {"services.planner": ("services.kg_api",), "services.agent": ("services.planner", "services.kg_api"),
                  "services.mcp_server": ("services.planner", "services.kg_api"),
                  "services.webapp": ("services.planner", "services.kg_api")}
PACKAGES = ("kg_schema", "services", "evaluation", "bench", "cli")


def _owner(module: str) -> tuple[int, str] | None:
    for level, names in enumerate(LAYERS):
        for name in names:
            if module == name or module.startswith(name + "."):
                return level, name
    return None


def _modules() -> list[tuple[str, Path]]:
    out = []
    for package in PACKAGES:
        for path in sorted((PROJECT_ROOT / package).rglob("*.py")):
            parts = path.relative_to(PROJECT_ROOT).with_suffix("").parts
            out.append((".".join(p for p in parts if p != "__init__"), path))
    return out


def _imports(path: Path) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found += [(node.lineno, f"{node.module}.{alias.name}") for alias in node.names]
    return found


def violations() -> list[str]:
    bad = []
    for module, path in _modules():
        mine = _owner(module)
        if module == "services":  # the namespace's own __init__
            continue
        if mine is None:
            bad.append(f"{module}: in no layer (add it to LAYERS in this test and to docs/architecture.md)")
            continue
        for line, target in _imports(path):
            theirs = _owner(target)
            if theirs is None or theirs[1] == mine[1]:
                continue
            where = f"{path.relative_to(PROJECT_ROOT)}:{line} imports {target}"
            if theirs[0] >= mine[0]:
                bad.append(f"{where}: layer {theirs[1]} is not below {mine[1]}")
            elif theirs[1] in FORBIDDEN.get(mine[1], ()):
                bad.append(f"{where}: {mine[1]} may not import {theirs[1]} (its knowledge comes over HTTP)")
            elif theirs[1] in SERVICES_ABOVE.get(mine[1], ()):
                allowed = CONTRACTS.get(theirs[1], ())
                if not any(target == a or target.startswith(a + ".") for a in allowed):
                    bad.append(f"{where}: {mine[1]} reaches {theirs[1]} only through {', '.join(allowed) or 'HTTP'}")
    return bad


def test_no_module_imports_a_layer_above_its_own() -> None:
    assert violations() == []


@pytest.mark.parametrize(("source", "expected"), [
    ("from services.agent.episode import run_episode\n", "not below"),
    ("from services.planner.core import PlannerCore\n", "only through"),
    ("def f():\n    import cli.main\n", "not below"),
    ("from services.ingest.readers import read_dataset\n", "may not import"),
])
def test_the_check_catches_an_upward_import(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            source: str, expected: str) -> None:
    """The rule itself is tested: a planted upward import in the planner or agent is reported."""
    target = "services.planner" if any(w in source for w in ("agent", "cli", "ingest")) else "services.agent"
    module_path = tmp_path / f"{target.replace('.', '/')}/planted.py"
    module_path.parent.mkdir(parents=True)
    module_path.write_text(source, encoding="utf-8")
    monkeypatch.setattr(__import__(__name__, fromlist=["_modules"]), "_modules",
                        lambda: [(f"{target}.planted", module_path)])
    monkeypatch.setattr(__import__(__name__, fromlist=["PROJECT_ROOT"]), "PROJECT_ROOT", tmp_path)
    found = violations()
    assert len(found) == 1 and expected in found[0], found


@pytest.mark.parametrize("layer", ["services.kg_api", "services.agent"])
def test_kg_api_and_the_agent_may_not_import_ingest(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                    layer: str) -> None:
    module_path = tmp_path / f"{layer.replace('.', '/')}/planted.py"
    module_path.parent.mkdir(parents=True)
    module_path.write_text("from services.ingest.readers import read_dataset\n", encoding="utf-8")
    monkeypatch.setattr(__import__(__name__, fromlist=["_modules"]), "_modules",
                        lambda: [(f"{layer}.planted", module_path)])
    monkeypatch.setattr(__import__(__name__, fromlist=["PROJECT_ROOT"]), "PROJECT_ROOT", tmp_path)
    (problem,) = violations()
    assert f"{layer} may not import services.ingest" in problem
