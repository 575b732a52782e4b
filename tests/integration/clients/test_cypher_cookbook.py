"""docs/cypher.md cannot drift: every ```cypher block in it runs against a real Neo4j holding a small
graph built by the project's ingest, returns rows, and returns the columns of the sample table
printed under it. `:param name => value` lines set parameters as Neo4j Browser does (the value is
evaluated by Neo4j itself)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import pytest

from kg_schema.paths import PROJECT_ROOT
from tests.integration.kg_api.kg_api_harness import GraphTruth

pytestmark = pytest.mark.integration
COOKBOOK = PROJECT_ROOT / "docs" / "cypher.md"
_BLOCK = re.compile(r"^## (?P<title>.+?)\n(?P<section>.*?)(?=^## |\Z)", re.M | re.S)
_CYPHER = re.compile(r"^```cypher\n(?P<body>.*?)^```\n", re.M | re.S)
_PARAM = re.compile(r"^:param\s+(?P<name>\w+)\s*=>\s*(?P<value>.+?);?\s*$")


@dataclass(frozen=True)
class Recipe:
    title: str
    query: str
    param_lines: dict[str, str]
    columns: list[str]


def recipes() -> list[Recipe]:
    found = []
    for section in _BLOCK.finditer(COOKBOOK.read_text()):
        for block in _CYPHER.finditer(section["section"]):
            params, lines = {}, []
            for line in block["body"].splitlines():
                m = _PARAM.match(line)
                if m:
                    params[m["name"]] = m["value"]
                else:
                    lines.append(line)
            after = section["section"][block.end():]
            header = next((line for line in after.splitlines() if line.startswith("|")), "")
            columns = [c.strip() for c in header.strip().strip("|").split("|")] if header else []
            found.append(Recipe(section["title"], "\n".join(lines).strip().rstrip(";"), params, columns))
    return found


RECIPES = recipes()


def test_the_cookbook_has_a_dozen_recipes_each_with_a_sample() -> None:
    assert len(RECIPES) >= 12
    assert all(r.columns for r in RECIPES), [r.title for r in RECIPES if not r.columns]
    for topic in ("Successors", "chains per ALFRED task type", "neighbourhood", "rare transition", "D_avg",
                  "Provenance", "vector index", "Paths between two concepts", "R2R vs REVERIE"):
        assert any(topic in r.title for r in RECIPES), topic


@pytest.mark.parametrize("recipe", RECIPES, ids=[r.title for r in RECIPES])
def test_recipe_returns_rows_with_the_documented_columns(recipe: Recipe, clients_graph: GraphTruth) -> None:
    params: dict[str, Any] = {name: clients_graph.rows(f"RETURN {value} AS v")[0]["v"]
                              for name, value in recipe.param_lines.items()}
    with clients_graph.driver.session(database=clients_graph.database) as session:
        result = session.run(recipe.query, params)
        rows = list(result)
        keys = list(result.keys())
    assert rows, f"{recipe.title}: no rows"
    assert keys == recipe.columns, f"{recipe.title}: columns {keys}, the sample shows {recipe.columns}"
