"""The graph test modules a benchmark reuses (their stand-ins and drivers), or a skip line."""
from __future__ import annotations

import sys
from pathlib import Path
from types import ModuleType

TEST_DIR = Path(__file__).resolve().parents[1] / 'test'


def graph_test_module(name: str, what: str) -> ModuleType | None:
    """``test/<name>.py`` imported, or None after printing why ``what`` is skipped (the module
    cannot be imported, or the nodes it runs are not built yet)."""
    sys.path.insert(0, str(TEST_DIR))
    try:
        module = __import__(name)
    except ImportError as exc:
        print(f'# {what} skipped: {exc}', flush=True)
        return None
    missing = module.missing_nodes()
    if missing:
        print(f'# {what} skipped: not built yet: {", ".join(missing)}', flush=True)
        return None
    return module
