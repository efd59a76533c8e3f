"""Find installed share files both on a colcon install and in a pip virtual environment.

On a colcon/ament install AMENT_PREFIX_PATH lists the prefixes; in a venv built from
PyPI wheels it is unset and message definitions lie under ``<venv>/share/<package>``.
The source tree is the last resort so that an editable checkout finds its own config.
"""
from __future__ import annotations

import os
from pathlib import Path
import sys

SOURCE_ROOT = Path(__file__).resolve().parent.parent


def share_prefixes() -> list[Path]:
    """Candidate ``share`` directories, most specific first."""
    prefixes: list[Path] = []
    for entry in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if entry:
            prefixes.append(Path(entry) / 'share')
    prefixes.append(Path(sys.prefix) / 'share')
    prefixes.append(Path(sys.base_prefix) / 'share')
    return prefixes


def find_share_file(package: str, relative: str) -> Path:
    """Path of ``share/<package>/<relative>``; FileNotFoundError lists where it looked."""
    tried = []
    for share in share_prefixes():
        candidate = share / package / relative
        tried.append(str(candidate))
        if candidate.is_file():
            return candidate
    if package == 'fdtsmc_ros':
        candidate = SOURCE_ROOT / relative
        tried.append(str(candidate))
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f'{package}/{relative} not found; looked in: ' + ', '.join(tried))


def config_file(name: str) -> Path:
    """A params file shipped in ``config/`` (``rig`` or ``rig.yaml``)."""
    if not name.endswith('.yaml'):
        name += '.yaml'
    return find_share_file('fdtsmc_ros', 'config/' + name)
