"""Settings, env file handling and migration file discovery (no server needed)."""

from __future__ import annotations

import pytest

from kg_schema.errors import MigrationError
from kg_schema.migrations import discover
from kg_schema.paths import MIGRATIONS_DIR, PROJECT_ROOT
from kg_schema.settings import Neo4jConfig
from services.neo4j_local.envfile import read_env, update_env


def test_env_prefix_and_no_password_default(monkeypatch, tmp_path):
    monkeypatch.setenv("EVENTKG_NEO4J_URI", "bolt://example:1234")
    monkeypatch.delenv("EVENTKG_NEO4J_PASSWORD", raising=False)
    cfg = Neo4jConfig(_env_file=None)  # type: ignore[call-arg]
    assert cfg.neo4j_uri == "bolt://example:1234"
    assert cfg.neo4j_password is None


def test_update_env_keeps_other_lines(tmp_path):
    path = tmp_path / ".env"
    path.write_text("# mine\nOTHER=1\nEVENTKG_NEO4J_PASSWORD=old\n")
    update_env(path, {"EVENTKG_NEO4J_PASSWORD": "new", "EVENTKG_NEO4J_URI": "bolt://x:1"})
    assert read_env(path) == {"OTHER": "1", "EVENTKG_NEO4J_PASSWORD": "new", "EVENTKG_NEO4J_URI": "bolt://x:1"}
    assert path.read_text().startswith("# mine\n")
    assert oct(path.stat().st_mode & 0o777) == "0o600"


def test_migrations_are_numbered_and_substitute_dimension():
    files = discover(MIGRATIONS_DIR)
    assert [f.version for f in files] == sorted({f.version for f in files})
    statements = [s for f in files for s in f.statements(384)]
    assert any("`vector.dimensions`: 384" in s for s in statements)
    assert not any("{{" in s for s in statements)


def test_badly_named_migration_is_refused(tmp_path):
    (tmp_path / "001_init.cypher").write_text("RETURN 1;")
    with pytest.raises(MigrationError, match="V<number>__<name>"):
        discover(tmp_path)


def test_env_example_documents_every_setting():
    import importlib

    spec = importlib.util.spec_from_file_location("gen_env", PROJECT_ROOT / "scripts" / "gen_env_example.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    documented = {line.split("=", 1)[0] for line in (PROJECT_ROOT / ".env.example").read_text().splitlines()
                  if line and not line.startswith("#")}
    for module, name, _ in gen.MODELS:
        model = getattr(importlib.import_module(module), name)
        for field in model.model_fields:
            var = f"{model.model_config.get('env_prefix', '')}{field}".upper()
            assert var in documented, f"{var} missing: run scripts/gen_env_example.py"
