"""``deploy`` is a top-level directory of the repository, not an installed package: make
it importable however pytest was started (``--import-mode=importlib`` adds no paths)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
