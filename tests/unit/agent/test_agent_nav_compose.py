"""`eventkg eval nav` reaches the docker-compose services with its defaults (no flags needed)."""

from __future__ import annotations

from urllib.parse import urlparse

import yaml

from kg_schema.paths import PROJECT_ROOT
from services.agent.settings import AgentSettings


def test_agent_defaults_are_the_ports_compose_publishes() -> None:
    services = yaml.safe_load((PROJECT_ROOT / "docker-compose.yml").read_text())["services"]
    settings = AgentSettings(_env_file=None)  # type: ignore[call-arg]
    for name, url in (("planner", settings.planner_url), ("kg_api", settings.kg_api_url)):
        parsed = urlparse(url)
        published = [str(p) for p in services[name]["ports"]]
        assert f"{parsed.hostname}:{parsed.port}:{parsed.port}" in published, (name, published)
