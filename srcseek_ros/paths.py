"""Where the package's shared files (``config/``) are, in a source tree or an install."""

import os
from pathlib import Path

PACKAGE = 'srcseek_ros'


def share_dir() -> Path:
    """Find the package's share directory: the source tree, else the ament index."""
    source = Path(__file__).resolve().parent.parent
    if (source / 'package.xml').is_file() and (source / 'config').is_dir():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(PACKAGE))
    except (ImportError, LookupError, ValueError):
        pass
    # An install prefix without AMENT_PREFIX_PATH set: <prefix>/lib/pythonX.Y/site-packages.
    prefix = Path(__file__).resolve().parents[4]
    candidate = prefix / 'share' / PACKAGE
    if candidate.is_dir():
        return candidate
    raise FileNotFoundError(f'cannot find the {PACKAGE} share directory (config/); '
                            f'source the install (setup.bash) or run from the source tree')


def config_file(name: str) -> str:
    """Path of ``config/<name>`` (a scenario or robot params file)."""
    path = share_dir() / 'config' / name
    if not path.is_file():
        raise FileNotFoundError(f'no such config file: {path}')
    return os.fspath(path)
