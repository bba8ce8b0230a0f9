"""Which software produced a result: the package version and, from a git checkout, the commit.

A sweep resumed over days, or a session analysed next to one from last month, is only
comparable if each result says what it ran on (a model change between two cells of one
population moves its fractions without anyone seeing it). Recorded in protocol.json and in each
sweep cell's rows; the sweep's summary counts the cells per software.
"""
from __future__ import annotations

import functools
import subprocess
from importlib import metadata
from pathlib import Path

UNKNOWN_COMMIT = 'no git checkout'


def _git(repo: Path, *args: str) -> str | None:
    try:
        # --no-optional-locks: `status` would otherwise refresh the index under its lock, and
        # a sweep's workers and a test run's processes ask at once.
        out = subprocess.run(['git', '--no-optional-locks', '-C', str(repo), *args],
                             capture_output=True, text=True, timeout=10.0, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


@functools.lru_cache(maxsize=1)
def software_id() -> str:
    """``pam_pogo <version> <commit>``; the commit is the source tree's (this module resolved
    through colcon's symlinks), with ``+dirty`` when tracked files differ from it (``+dirty?``
    when that could not be read), or :data:`UNKNOWN_COMMIT` for an install without one."""
    try:
        version = metadata.version('pam_pogo_core')
    except metadata.PackageNotFoundError:
        version = 'unknown version'
    here = Path(__file__).resolve().parent
    commit = _git(here, 'rev-parse', '--short=12', 'HEAD')
    if not commit:
        return f'pam_pogo {version} {UNKNOWN_COMMIT}'
    status = _git(here, 'status', '--porcelain', '--untracked-files=no')
    mark = '+dirty?' if status is None else '+dirty' if status else ''
    return f'pam_pogo {version} {commit}{mark}'
