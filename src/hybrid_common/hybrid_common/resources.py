"""Where the installed configuration lives: ``config/`` (robot, controllers, scenarios).

``config/`` is installed as share data of the ``hybrid_bringup`` package (``share/hybrid_bringup/config``)
and found through ``ament_index_python``, as any ROS 2 package finds its resources. For an editable
install (``pip install -e``, what ``make`` does) the package is not in an ament index; then the
source tree's ``config/`` beside ``src/`` is used. The environment variable ``HYBRID_CONFIG_DIR``
overrides both (a folder of the same layout).

The nodes below ``hybrid_bringup`` look the folder up by package name at run time; they do not import
``hybrid_bringup`` (which builds on them), exactly as a node finds another package's share data that
a launch file would otherwise pass as a path.
"""

from __future__ import annotations

import os
from pathlib import Path

PROJECT_PACKAGES: tuple[str, ...] = (
    'hybrid_common',
    'arm_sim',
    'wall_sensor',
    'hybrid_leader',
    'hybrid_follower',
    'hybrid_bringup',
    'hybrid_analysis',
)
"""The project's ament_python packages, each building only on those before it."""

CONFIG_PACKAGE = 'hybrid_bringup'
"""The package whose share folder holds ``config/``."""

CONFIG_ENV = 'HYBRID_CONFIG_DIR'
"""Environment variable that replaces the config folder (same layout as ``config/``)."""

_SOURCE_CONFIG = Path(__file__).resolve().parents[3] / 'config'  # src/hybrid_common/hybrid_common -> repo root


def config_dir() -> Path:
    """The config folder: ``$HYBRID_CONFIG_DIR``, else the installed share data, else the source tree."""
    override = os.environ.get(CONFIG_ENV)
    if override:
        return Path(override)
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # no ROS 2 Python packages at all: only the source tree can hold it
        return _SOURCE_CONFIG
    try:
        installed = Path(get_package_share_directory(CONFIG_PACKAGE)) / 'config'
    except (PackageNotFoundError, ValueError, OSError):  # OSError: no AMENT_PREFIX_PATH (not a sourced workspace)
        return _SOURCE_CONFIG
    return installed if installed.is_dir() else _SOURCE_CONFIG


def scenario_dir() -> Path:
    """``config/scenarios``: the named scenarios."""
    return config_dir() / 'scenarios'
