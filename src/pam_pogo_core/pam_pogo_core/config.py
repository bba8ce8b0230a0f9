"""Locating and loading the workcell's YAML configuration.

The repository's ``config/`` folder is installed to ``share/pam_pogo_core/config``. Lookup order:
``$PAM_POGO_CONFIG_DIR``, the installed share directory, then the source tree.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import yaml

from pam_pogo_core.errors import ConfigError

_ENV = 'PAM_POGO_CONFIG_DIR'


def config_dir() -> Path:
    """Return the directory holding the workcell configuration.

    Raises:
        ConfigError: no configuration directory can be found.
    """
    env = os.environ.get(_ENV)
    if env:
        path = Path(env)
        if not path.is_dir():
            raise ConfigError(f'{_ENV}={env} is not a directory')
        return path
    here = Path(__file__).resolve()
    # Source tree (also what a symlink install points at): <repo>/src/pam_pogo_core/pam_pogo_core
    for parent in here.parents:
        candidate = parent / 'config'
        if (candidate / 'geometry.yaml').is_file():
            return candidate
    try:
        from ament_index_python.packages import get_package_share_directory
        candidate = Path(get_package_share_directory('pam_pogo_core')) / 'config'
        if (candidate / 'geometry.yaml').is_file():
            return candidate
    except Exception:  # noqa: BLE001 - ament index absent outside a ROS environment
        pass
    raise ConfigError('cannot find the config directory; set PAM_POGO_CONFIG_DIR')


def resolve(path: Path | str) -> Path:
    """Resolve a config file name: absolute or existing paths as given, else under config_dir()."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    return config_dir() / p


def load_yaml(path: Path | str) -> dict[str, Any]:
    """Load a YAML mapping from ``path`` (see :func:`resolve`).

    Raises:
        ConfigError: missing file, bad YAML, or not a mapping.
    """
    p = resolve(path)
    try:
        with open(p, encoding='utf-8') as f:
            data = yaml.safe_load(f)
    except FileNotFoundError as exc:
        raise ConfigError(f'config file not found: {p}') from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f'bad YAML in {p}: {exc}') from exc
    if not isinstance(data, dict):
        raise ConfigError(f'{p}: expected a mapping at top level')
    return data


def require_number(mapping: dict[str, Any], key: str, where: str, lo: float | None = None,
                   hi: float | None = None, *, lo_open: bool = False) -> float:
    """``mapping[key]`` as a finite float within [lo, hi] (``lo_open``: > lo), or a
    ConfigError naming ``where.key`` (a bool is no number)."""
    value = require(mapping, key, where)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f'{where}.{key}: expected a number, got {value!r}')
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f'{where}.{key}: must be finite, got {v}')
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ConfigError(f'{where}.{key}: must be {">" if lo_open else ">="} {lo}, got {v}')
    if hi is not None and v > hi:
        raise ConfigError(f'{where}.{key}: must be <= {hi}, got {v}')
    return v


def require(mapping: dict[str, Any], key: str, where: str) -> Any:
    """Return ``mapping[key]`` or raise a ConfigError naming the missing key and file section."""
    if key not in mapping:
        raise ConfigError(f'{where}: missing key {key!r}')
    return mapping[key]
