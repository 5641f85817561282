"""
Complete ``ros2msg`` definitions and type hashes of ROS 2 message types, from the ament index.

A bag stores, per schema, the type's ``.msg`` text followed by every type it depends on
(recursively), each preceded by a line of 80 ``=`` and a ``MSG: pkg/Type`` line.  This is
the text rosbag2 writes (``LocalMessageDefinitionSource``), reproduced exactly: the same
field-type pattern, dependencies visited in sorted order, each type included once.

The ``.msg`` files live in ``<prefix>/share/<pkg>/msg/`` of an ament prefix: the
``AMENT_PREFIX_PATH`` entries on a ROS install, and this interpreter's prefix (a venv
holding ROS 2 from PyPI wheels, which has an ament index but may not set the variable).
"""

import functools
import json
import os
from pathlib import Path
import re
import sys
from typing import Dict, List, Optional, Tuple

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

DELIMITER = '=' * 80
ENCODING = 'ros2msg'

# Field types of .msg lines ("geometry_msgs/Vector3 linear", "float64[36] covariance"), as
# rosbag2 matches them; "^" is the start of the text only, hence the explicit "\n".
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'))
_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(rf'^({_NAME})/(?:({_NAME})/)?({_NAME})$')
_MAX_DEPTH = 50


class DefinitionNotFoundError(LookupError):
    """No ``.msg`` definition for a type (unknown package or type, or a malformed name)."""


def split_type_name(type_name: str) -> Tuple[str, str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> ``(pkg, 'msg', Type)``; raise on anything else."""
    m = _TYPE_NAME.match(type_name)
    if m is None:
        raise DefinitionNotFoundError(
            f'{type_name!r} is not a ROS 2 type name (expected pkg/msg/Type)')
    package, interface, name = m.groups()
    return package, interface or 'msg', name


def normalize_type_name(type_name: str) -> str:
    """Return the canonical ``pkg/msg/Type`` spelling of a type name."""
    package, interface, name = split_type_name(type_name)
    return f'{package}/{interface}/{name}'


def _venv_share(package: str) -> Optional[Path]:
    prefix = Path(sys.prefix)
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / package
    return prefix / 'share' / package if marker.exists() else None


@functools.lru_cache(maxsize=None)
def package_share(package: str) -> Path:
    """Return the share directory of an installed ROS package."""
    if os.environ.get('AMENT_PREFIX_PATH'):
        try:
            return Path(get_package_share_directory(package))
        except PackageNotFoundError:
            pass
    share = _venv_share(package)
    if share is None:
        raise DefinitionNotFoundError(f'package {package!r} is not installed in any ament '
                                      'prefix (AMENT_PREFIX_PATH or this Python prefix)')
    return share


def _interface_file(type_name: str, suffix: str) -> Path:
    package, interface, name = split_type_name(type_name)
    return package_share(package) / interface / f'{name}{suffix}'


@functools.lru_cache(maxsize=None)
def _msg_text(type_name: str) -> str:
    path = _interface_file(type_name, '.msg')
    try:
        return path.read_text(encoding='utf-8')
    except FileNotFoundError:
        raise DefinitionNotFoundError(f'no message definition for {type_name!r} '
                                      f'(looked for {path})') from None
    except (OSError, UnicodeDecodeError) as e:
        raise DefinitionNotFoundError(f'cannot read {path}: {e}') from None


def dependencies(text: str, package: str) -> List[str]:
    """Return the non-primitive field types of a ``.msg`` text, sorted (rosbag2's rule)."""
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        field_type = m.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def full_definition(type_name: str) -> str:
    """Return the complete ``ros2msg`` definition of ``type_name``, as rosbag2 writes it."""
    split_type_name(type_name)
    seen = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise DefinitionNotFoundError(
                f'definition of {type_name!r} nests deeper than {_MAX_DEPTH} levels')
        text = _msg_text(name)
        out = text
        for dep in dependencies(text, split_type_name(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out += f'\n{DELIMITER}\nMSG: {dep}\n' + append(dep, depth - 1)
        return out

    return append(type_name, _MAX_DEPTH)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """Return the type's ``RIHS01_...`` description hash (from its ``.json``), or ''."""
    try:
        path = _interface_file(type_name, '.json')
        hashes: List[Dict[str, str]] = json.loads(path.read_text(encoding='utf-8'))[
            'type_hashes']
    except (DefinitionNotFoundError, OSError, ValueError, KeyError, TypeError):
        return ''
    wanted = normalize_type_name(type_name)
    for entry in hashes:
        if isinstance(entry, dict) and entry.get('type_name') == wanted:
            return str(entry.get('hash_string', ''))
    return ''
