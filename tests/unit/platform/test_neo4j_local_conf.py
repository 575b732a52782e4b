"""The local server's generated neo4j.conf: memory sizes and the vector-index population buffer."""

from __future__ import annotations

import pytest

from kg_schema.errors import ConfigError
from services.neo4j_local.server import LocalNeo4j, size_mb, vector_population_buffer_mb


@pytest.mark.parametrize(("size", "mb"), [("4g", 4096.0), ("512m", 512.0), ("2048k", 2.0), ("1G", 1024.0)])
def test_size_mb(size: str, mb: float) -> None:
    assert size_mb(size) == mb


def test_a_bad_size_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match="memory size"):
        size_mb("four gigs")


def test_the_population_buffer_scales_with_the_heap(tmp_path) -> None:
    assert vector_population_buffer_mb("4g") == 128.0 and vector_population_buffer_mb("256m") == 16.0
    server = LocalNeo4j(home=tmp_path, lib_dir=tmp_path / "lib", bolt_port=7999, http_port=7998, heap="4g")
    server.write_config()
    conf = (tmp_path / "conf" / "neo4j.conf").read_text()
    assert "internal.dbms.index.vector.population_ram_buffer_size=128.0" in conf
    assert "server.bolt.listen_address=127.0.0.1:7999" in conf
    # Neo4j Browser's product analytics off (its banner gone): the 5.26 name, which strict validation knows.
    assert "\nclient.allow_telemetry=false\n" in conf
