from __future__ import annotations

import subprocess
import sys


def test_help_lists_areas():
    out = subprocess.run([sys.executable, "-m", "cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for area in ("neo4j", "migrate"):
        assert area in out.stdout


def test_missing_password_is_one_line_error(tmp_path):
    env = {"PATH": "/usr/bin:/bin", "EVENTKG_PROJECT_ROOT": str(tmp_path), "HOME": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-m", "cli", "migrate"], capture_output=True, text=True,
                          env=env, cwd=str(tmp_path))
    assert proc.returncode == 2
    assert "EVENTKG_NEO4J_PASSWORD is not set" in proc.stderr
    assert "Traceback" not in proc.stderr
