"""Where the project keeps its local, git-ignored state."""

from __future__ import annotations

import os
from pathlib import Path

# Editable installs (the only supported kind) resolve this to the repository root.
PROJECT_ROOT = Path(os.environ.get("EVENTKG_PROJECT_ROOT", Path(__file__).resolve().parents[1]))
MIGRATIONS_DIR = PROJECT_ROOT / "migrations"
LOCAL_ENV_FILE = PROJECT_ROOT / ".env"
CACHE_DIR = PROJECT_ROOT / ".cache"
DEFAULT_DATA_DIR = PROJECT_ROOT.parent / "shared" / "data"
