"""Message types of the bag layer: a rosbags type store and rosbag2 ``ros2msg`` schema texts.

The type store is rosbags' Jazzy store plus every ``rbt_msgs`` message. The ``.msg`` files are
found through the ament index when the workspace is sourced, else in the source tree
(``src/rbt_msgs/msg``), so ROS-free tests work without sourcing anything.

Schema texts follow rosbag2 (``ros2msg``): the type's own ``.msg`` text, then for every dependency
(depth first, each once) a line of 80 ``=``, ``MSG: pkg/Type`` and that type's ``.msg`` text. The
installed ``.msg`` files are used where they exist (comments and all, as rosbag2 does); a type
without one falls back to the text rosbags generates from its field definitions.
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from .errors import UnknownTypeError

#: Package whose messages are added to the Jazzy store.
RBT_MSGS_PACKAGE = "rbt_msgs"
#: Separator between definitions in a ``ros2msg`` schema (rosbag2, Foxglove, rosbags agree).
SCHEMA_SEPARATOR = "=" * 80

_NODETYPE_NAME = 2
_NODETYPE_ARRAY = 3
_NODETYPE_SEQUENCE = 4


def _source_tree_msg_dir(package: str) -> Path | None:
    """``src/<package>/msg`` of this checkout, if it exists (works from src/ and install/ symlinks)."""
    candidates: list[Path] = []
    root = os.environ.get("RBT_ROOT")
    if root:
        candidates.append(Path(root) / "src" / package / "msg")
    here = Path(__file__).resolve()
    # src/rbt_bag/rbt_bag/types.py -> src/
    candidates.append(here.parents[2] / package / "msg")
    for cand in candidates:
        if cand.is_dir():
            return cand
    return None


def _share_msg_dirs(package: str) -> list[Path]:
    """Directories that may hold ``<package>``'s installed ``.msg`` files, best first."""
    dirs: list[Path] = []
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )

        with contextlib.suppress(PackageNotFoundError, LookupError, ValueError, OSError):
            dirs.append(Path(get_package_share_directory(package)) / "msg")
    except ImportError:
        pass
    dirs.append(Path(sys.prefix) / "share" / package / "msg")
    return [d for d in dirs if d.is_dir()]


def msg_file(msgtype: str) -> Path | None:
    """The installed (or, for rbt_msgs, source-tree) ``.msg`` file of ``pkg/msg/Type``, if any."""
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        return None
    package, _, name = parts
    dirs = _share_msg_dirs(package)
    src = _source_tree_msg_dir(package)
    if src is not None:
        dirs.append(src)
    for d in dirs:
        path = d / f"{name}.msg"
        if path.is_file():
            return path
    return None


@functools.lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The Jazzy type store plus all rbt_msgs messages (built once, then cached).

    Raises:
        UnknownTypeError: the rbt_msgs ``.msg`` files cannot be found.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    msg_dirs = _share_msg_dirs(RBT_MSGS_PACKAGE)
    src = _source_tree_msg_dir(RBT_MSGS_PACKAGE)
    if src is not None:
        msg_dirs.append(src)
    if not msg_dirs:
        raise UnknownTypeError(
            "rbt_msgs .msg files not found: source the workspace (install/setup.bash) or run from the "
            "repository checkout (src/rbt_msgs/msg)"
        )
    types = {}
    for path in sorted(msg_dirs[0].glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(encoding="utf-8"), f"rbt_msgs/msg/{path.stem}"))
    store.register(types)
    return store


def _dependencies(store: Typestore, msgtype: str, seen: dict[str, None]) -> None:
    """Append the nested message types of ``msgtype`` to ``seen``, depth first, each once."""
    if msgtype not in store.fielddefs:
        raise UnknownTypeError(f"message type {msgtype!r} is not in the type store")
    for _name, desc in store.fielddefs[msgtype][1]:
        sub: str | None = None
        if desc[0] == _NODETYPE_NAME:
            sub = str(desc[1])
        elif desc[0] in (_NODETYPE_ARRAY, _NODETYPE_SEQUENCE):
            inner: Any = desc[1]
            (subkind, subname), _count = inner
            if subkind == _NODETYPE_NAME:
                sub = str(subname)
        if sub is not None and sub not in seen:
            seen[sub] = None
            _dependencies(store, sub, seen)


def _own_text(store: Typestore, msgtype: str) -> str:
    """The ``.msg`` text of one type (installed file, else generated), ending with a newline."""
    path = msg_file(msgtype)
    if path is not None:
        text = path.read_text(encoding="utf-8")
    else:
        text, _ = store.gendefhash(msgtype, {}, ros_version=2)
    return text if text.endswith("\n") else text + "\n"


def _short_name(msgtype: str) -> str:
    """``pkg/msg/Type`` -> ``pkg/Type`` (the form used after ``MSG:``)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) == 3 else msgtype


@functools.lru_cache(maxsize=256)
def msg_definition(msgtype: str) -> str:
    """Full ``ros2msg`` schema text of ``pkg/msg/Type`` with all its dependencies.

    Raises:
        UnknownTypeError: the type (or a dependency) is not in :func:`typestore`.
    """
    store = typestore()
    deps: dict[str, None] = {}
    _dependencies(store, msgtype, deps)
    parts = [_own_text(store, msgtype)]
    parts.extend(f"{SCHEMA_SEPARATOR}\nMSG: {_short_name(dep)}\n{_own_text(store, dep)}" for dep in deps)
    return "".join(parts)


def type_hash(msgtype: str) -> str:
    """REP-2011 ``RIHS01_...`` hash of the type (stored as ``type_description_hash``)."""
    store = typestore()
    if msgtype not in store.fielddefs:
        raise UnknownTypeError(f"message type {msgtype!r} is not in the type store")
    return store.hash_rihs01(msgtype)


def known_types() -> list[str]:
    """Names of all types in :func:`typestore`, sorted."""
    return sorted(typestore().fielddefs)
