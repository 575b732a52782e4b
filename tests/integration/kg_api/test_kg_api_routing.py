"""The routing URI schemes against real servers: kg_api over `neo4j://` (a routing driver: it asks the
server for its routing table and sends each read to a reader), and over `neo4j+s://` (routing and
TLS, the scheme of Aura and of a cluster behind a public certificate) against a local server whose
Bolt certificate a throw-away CA signed, trusted through SSL_CERT_FILE as a system CA would be. The
answers equal those over `bolt://`."""

from __future__ import annotations

import asyncio
import datetime
import ipaddress
import os
import secrets
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import neo4j
import pytest

from bench import harness as bm
from kg_schema.graph import Dataset
from kg_schema.paths import PROJECT_ROOT
from services.kg_api.store import open_service_driver
from services.neo4j_local.server import LocalNeo4j, free_port
from tests.integration.kg_api.kg_api_harness import app_settings, build_graph

if TYPE_CHECKING:
    from tests.conftest import Neo4jServer
    from tests.integration.kg_api.conftest import AppFactory
    from tests.integration.kg_api.kg_api_harness import GraphTruth

pytestmark = pytest.mark.integration
GRAPH_TASKS = 5  # per dataset, for the TLS server's own graph


def _retrievals(url: str, truth: GraphTruth) -> list[list[dict[str, Any]]]:
    out = []
    for dataset in Dataset:
        for event in truth.busiest_events(dataset.value, n=2):
            r = httpx.post(url + "/v1/retrieve", json={"text": event["text"] + " slowly", "k": 3}, timeout=30)
            assert r.status_code == 200, r.text
            out.append(r.json()["hits"])
    return out


def _assert_same_answers(got: list[list[dict[str, Any]]], expected: list[list[dict[str, Any]]]) -> None:
    """The same hits and successors; scores up to the float noise of two processes embedding one text."""
    assert len(got) == len(expected) and all(expected)
    for a, b in zip(got, expected, strict=True):
        assert [(h["event"], h["successors"]) for h in a] == [(h["event"], h["successors"]) for h in b]
        assert [h["score"] for h in a] == pytest.approx([h["score"] for h in b], abs=1e-5)


def _routing_uri(bolt_uri: str) -> str:
    return "neo4j://" + bolt_uri.split("://", 1)[1]


def test_a_routing_driver_is_what_neo4j_scheme_gives_and_its_reads_reach_the_server(
        neo4j_server: Neo4jServer, kg_graph: GraphTruth) -> None:
    settings = app_settings(neo4j_server, neo4j_uri=_routing_uri(neo4j_server.uri))

    async def check() -> dict[str, Any]:
        driver = open_service_driver(settings)
        try:
            assert isinstance(driver, neo4j.AsyncNeo4jDriver)  # routing, not the direct AsyncBoltDriver
            records, _, _ = await driver.execute_query("CALL dbms.routing.getRoutingTable({}, $db) "
                                                       "YIELD servers RETURN servers", db=settings.neo4j_database,
                                                       routing_=neo4j.RoutingControl.READ)
            return {s["role"]: s["addresses"] for s in records[0]["servers"]}
        finally:
            await driver.close()

    table = asyncio.run(check())
    # The one server is router, reader and writer, at the address it advertises: the tests' server.
    address = neo4j_server.uri.split("://", 1)[1]
    assert table == {"WRITE": [address], "READ": [address], "ROUTE": [address]}


def test_kg_api_over_neo4j_scheme_answers_as_over_bolt(start_app: AppFactory, neo4j_server: Neo4jServer,
                                                       kg_graph: GraphTruth) -> None:
    with start_app() as bolt_url:
        expected = _retrievals(bolt_url, kg_graph)
    with start_app(neo4j_uri=_routing_uri(neo4j_server.uri)) as routed_url:
        assert httpx.get(routed_url + "/readyz", timeout=10).status_code == 200
        _assert_same_answers(_retrievals(routed_url, kg_graph), expected)
        stats = httpx.get(routed_url + "/v1/stats", timeout=30)
        assert stats.status_code == 200 and stats.json()["labels"]["Event"] == len(kg_graph.events())


# --- neo4j+s:// against a local server with a certificate of a throw-away CA ---------------------------

def _certificates(folder: Path) -> Path:
    """A CA, and a Bolt certificate it signs for localhost and 127.0.0.1, in Neo4j's layout; returns
    the CA's PEM file."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.UTC)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "eventkg test CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=5))
          .not_valid_after(now + datetime.timedelta(days=1))
          .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "localhost")]))
            .issuer_name(ca_name).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(x509.SubjectAlternativeName([x509.DNSName("localhost"),
                                                        x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                           critical=False)
            .sign(ca_key, hashes.SHA256()))
    for sub in ("trusted", "revoked"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    (folder / "private.key").write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                                           serialization.PrivateFormat.PKCS8,
                                                           serialization.NoEncryption()))
    (folder / "public.crt").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    ca_file = folder.parent / "ca.pem"
    ca_file.write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    return ca_file


class TlsServer:
    def __init__(self, server: LocalNeo4j, password: str, ca_file: Path) -> None:
        self.server, self.password, self.ca_file = server, password, ca_file

    def uri(self, scheme: str) -> str:
        return f"{scheme}://localhost:{self.server.bolt_port}"

    def env(self, scheme: str) -> dict[str, str]:
        return bm.child_env(EVENTKG_NEO4J_URI=self.uri(scheme), EVENTKG_NEO4J_USER="neo4j",
                            EVENTKG_NEO4J_PASSWORD=self.password, EVENTKG_NEO4J_DATABASE="neo4j",
                            SSL_CERT_FILE=str(self.ca_file))


@pytest.fixture(scope="module")
def tls_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TlsServer]:
    root = tmp_path_factory.mktemp("neo4j-tls")
    ca_file = _certificates(root / "bolt-tls")
    server = LocalNeo4j(home=root / "home", lib_dir=PROJECT_ROOT / ".neo4j" / "lib", bolt_port=free_port(),
                        http_port=free_port(), heap="512m", pagecache="128m", browser=False,
                        bolt_tls=root / "bolt-tls")
    password = secrets.token_urlsafe(12)
    server.set_initial_password(password)
    server.start(timeout=180)
    try:
        yield TlsServer(server, password, ca_file)
    finally:
        server.stop()


def test_neo4j_s_scheme_verifies_the_certificate_and_kg_api_serves_over_it(tls_server: TlsServer,
                                                                           tmp_path: Path) -> None:
    from tests.conftest import Neo4jServer as Server

    plain = Server(tls_server.server.bolt_uri, "neo4j", tls_server.password)
    with neo4j.GraphDatabase.driver(plain.uri, auth=(plain.user, plain.password)) as driver:
        build_graph(driver, "neo4j", limit=GRAPH_TASKS)
    # Without the CA the certificate is refused: the connection really is verified TLS.
    untrusted = {k: v for k, v in tls_server.env("neo4j+s").items() if k != "SSL_CERT_FILE"}
    untrusted["SSL_CERT_FILE"] = str(tmp_path / "no-such-ca.pem")
    probe = ("import neo4j, os; d = neo4j.GraphDatabase.driver(os.environ['EVENTKG_NEO4J_URI'], "
             "auth=('neo4j', os.environ['EVENTKG_NEO4J_PASSWORD'])); d.verify_connectivity(); "
             "print(d.execute_query('CALL dbms.components() YIELD name RETURN name').records[0]['name'])")
    refused = subprocess.run([sys.executable, "-c", probe], env=untrusted, capture_output=True, text=True, timeout=120)
    assert refused.returncode != 0 and "certificate" in (refused.stderr + refused.stdout).lower()
    trusted = subprocess.run([sys.executable, "-c", probe], env=tls_server.env("neo4j+s"), capture_output=True,
                             text=True, timeout=120)
    assert trusted.returncode == 0 and trusted.stdout.strip() == "Neo4j Kernel", trusted.stderr

    answers: dict[str, Any] = {}
    for scheme in ("bolt", "neo4j+s"):
        port = free_port()
        argv = [sys.executable, "-m", "cli", "serve", "kg-api", "--host", "127.0.0.1", "--port", str(port),
                "--log-level", "warning"]
        with bm.serve_subprocess(argv, port, env={**tls_server.env(scheme), "PYTHONPATH": str(PROJECT_ROOT)},
                                 ready_path="/readyz", what=f"kg_api over {scheme}", timeout_s=300) as url:
            r = httpx.post(url + "/v1/retrieve/batch", timeout=60, json={"queries": [
                {"text": "pick up the apple on the counter", "k": 3},
                {"text": "walk down the hallway and stop at the door", "k": 3, "mode": "separate", "dataset": "r2r"}]})
            assert r.status_code == 200, r.text
            answers[scheme] = [res["hits"] for res in r.json()["results"]]
    _assert_same_answers(answers["neo4j+s"], answers["bolt"])
    assert os.environ.get("SSL_CERT_FILE") != str(tls_server.ca_file)  # the test process's trust is untouched
