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


def test_an_invalid_setting_from_the_environment_is_one_line_naming_the_variable(monkeypatch, capsys):
    from cli.main import main
    from services.agent.settings import get_agent_settings
    from tests.conftest import DATA_DIR

    monkeypatch.setenv("EVENTKG_MAX_MOVES", "abc")
    get_agent_settings.cache_clear()            # settings are read once per process
    code = main(["eval", "nav", "--data", str(DATA_DIR), "--dataset", "r2r", "--split", "val_seen",
                 "--limit", "1", "--quiet", "--set", "baselines=false"])
    get_agent_settings.cache_clear()
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "EVENTKG_MAX_MOVES='abc'" in err and "valid integer" in err


def test_the_navigation_plot_explains_itself(tmp_path):
    out = subprocess.run([sys.executable, "-m", "evaluation.nav_plot", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "rows" in out.stdout
    out = subprocess.run([sys.executable, "-m", "evaluation.nav_plot", str(tmp_path / "none"), "x.png"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "is not a folder" in out.stderr and "Traceback" not in out.stderr
