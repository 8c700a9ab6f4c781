"""Where robot descriptions come from: a URDF path, or a model of the ``example-robot-data`` wheel.

``example-robot-data`` (pinocchio's own robot collection, installed from PyPI as a cmeel wheel) has no
Python module: its files sit under ``<site-packages>/cmeel.prefix/share/example-robot-data/robots``,
and its URDFs name their meshes ``package://example-robot-data/robots/...``. This module finds that
folder, maps the short names of the arms this project uses to their URDFs, and rewrites ``package://``
URIs into absolute ``file://`` paths so any consumer (pinocchio's geometry loader, MuJoCo, RViz through
``/robot_description``) can open the meshes without a ROS package index.
"""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

from hybrid_common.config import ConfigError

ROBOT_DATA_PACKAGE = 'example-robot-data'
"""The distribution (and ``package://`` name) of pinocchio's robot collection."""

ROBOT_DATA_URDFS: dict[str, str] = {
    'ur3': 'ur_description/urdf/ur3_robot.urdf',
    'ur5': 'ur_description/urdf/ur5_robot.urdf',
    'ur10': 'ur_description/urdf/ur10_robot.urdf',
    'panda': 'panda_description/urdf/panda.urdf',
    'z1': 'z1_description/urdf/z1.urdf',
}
"""Short names accepted as ``robot.urdf: NAME``; any other file of the collection is ``example-robot-data:REL/PATH``."""

_PACKAGE_URI = re.compile(r'package://([^/"\s]+)/')


def robot_data_share() -> Path:
    """``.../share/example-robot-data`` of the installed wheel; ConfigError if it is not installed."""
    try:
        dist = importlib.metadata.distribution(ROBOT_DATA_PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        raise ConfigError(
            f'robot.urdf: the {ROBOT_DATA_PACKAGE} wheel is not installed (pip install {ROBOT_DATA_PACKAGE})'
        ) from None
    share = Path(str(dist.locate_file('cmeel.prefix/share/example-robot-data')))
    if not (share / 'robots').is_dir():
        raise ConfigError(f'robot.urdf: {ROBOT_DATA_PACKAGE} is installed but {share}/robots is missing')
    return share


def resolve_urdf(name: str, base_dir: Path, key: str = 'robot.urdf') -> Path:
    """The URDF file a config names: a short name of :data:`ROBOT_DATA_URDFS`, ``example-robot-data:REL``,
    or a path (relative to ``base_dir``, the folder of the file that names it)."""
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f'{key}: expected a URDF path or a robot name {sorted(ROBOT_DATA_URDFS)}, got {name!r}')
    if name in ROBOT_DATA_URDFS:
        path = robot_data_share() / 'robots' / ROBOT_DATA_URDFS[name]
    elif name.startswith(f'{ROBOT_DATA_PACKAGE}:'):
        path = robot_data_share() / 'robots' / name.split(':', 1)[1]
    else:
        path = (base_dir / name).resolve()
    if not path.is_file():
        raise ConfigError(f'{key}: URDF file {path} does not exist (names: {sorted(ROBOT_DATA_URDFS)})')
    return path


def package_dirs() -> list[str]:
    """Folders that hold ``package://`` packages: the one above ``example-robot-data`` when installed."""
    try:
        return [str(robot_data_share().parent)]
    except ConfigError:
        return []


def resolve_package_uris(urdf_text: str) -> str:
    """``package://PKG/rest`` -> ``file:///abs/PKG/rest`` for every package found in :func:`package_dirs`.

    A URI of an unknown package is left as it is (a consumer that needs the mesh will say so)."""
    roots = [Path(d) for d in package_dirs()]

    def replace(match: re.Match[str]) -> str:
        for root in roots:
            if (root / match.group(1)).is_dir():
                return f'file://{root / match.group(1)}/'
        return match.group(0)

    return _PACKAGE_URI.sub(replace, urdf_text)
