"""Message definitions and RIHS01 type hashes of the installed message packages."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Final

from quad_bag.layout import MSGDEF_SEPARATOR, BagError

# --- message definitions ---------------------------------------------------------------------

#: Field types of a .msg file, as rosbag2's MSG_FIELD_TYPE_REGEX matches them.
_FIELD_TYPE_RE: Final = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES: Final = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
    }
)
_STAMP_TYPES: Final = frozenset(
    {
        "std_msgs/Header",
        "std_msgs/msg/Header",
        "builtin_interfaces/Time",
        "builtin_interfaces/msg/Time",
    }
)


def share_search_paths() -> list[Path]:
    """Install prefixes whose ``share/<pkg>/msg`` may hold .msg files, in lookup order.

    ``AMENT_PREFIX_PATH`` (a sourced ROS install), then this interpreter's prefix (the ROS
    wheels install ``share/`` into the virtual environment).
    """
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return prefixes


def _split_type(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise BagError(f"message type: expected 'pkg/msg/Type' or 'pkg/Type', got {msgtype!r}")


def _interface_file(msgtype: str, suffix: str, search: Sequence[Path] | None) -> Path | None:
    pkg, ns, name = _split_type(msgtype)
    prefixes = list(share_search_paths() if search is None else search)
    if search is None:
        # A package imported from elsewhere: <prefix>/lib/pythonX.Y/site-packages/<pkg>.
        spec = importlib.util.find_spec(pkg)
        if spec is not None and spec.origin:
            prefixes.append(Path(spec.origin).resolve().parents[4])
    for prefix in prefixes:
        candidate = prefix / "share" / pkg / ns / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    return None


def message_definition(msgtype: str, search: Sequence[Path] | None = None) -> str:
    """Full ``ros2msg`` definition of ``msgtype`` with every nested type, as rosbag2 writes it.

    The root .msg text, then for each dependency not yet written (depth first, in sorted
    order) a line of 80 ``=``, ``MSG: pkg/Type`` and that type's text.
    """
    seen: set[str] = set()

    def expand(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message definition of {msgtype}: nesting deeper than 50 levels")
        path = _interface_file(name, ".msg", search)
        if path is None:
            raise BagError(
                f"message definition of {name}: expected share/{'/'.join(_split_type(name))}.msg "
                f"under one of {[str(p) for p in (search or share_search_paths())]}, found none"
            )
        text = path.read_text(encoding="utf-8")
        pkg = _split_type(name)[0]
        deps = set()
        for match in _FIELD_TYPE_RE.finditer(text):
            dep = match.group(1)
            if dep in _PRIMITIVES:
                continue
            deps.add(dep if "/" in dep else f"{pkg}/{dep}")
        out = text
        for dep in sorted(deps):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{MSGDEF_SEPARATOR}MSG: {dep}\n" + expand(dep, depth - 1)
        return out

    return expand(msgtype, 50)


def type_description_hash(msgtype: str, search: Sequence[Path] | None = None) -> str:
    """RIHS01 hash of ``msgtype`` from its installed type description, '' if not installed."""
    path = _interface_file(msgtype, ".json", search)
    if path is None:
        return ""
    full = "/".join(_split_type(msgtype))
    for entry in json.loads(path.read_text(encoding="utf-8")).get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""


def definition_has_leading_stamp(msgdef: str) -> bool:
    """Whether the first field of a definition is a ``std_msgs/Header`` or a ``Time``.

    Then the CDR payload starts (after the 4-byte encapsulation) with int32 sec, uint32
    nanosec, which :func:`leading_stamp_ns` reads without deserialising the message.
    """
    root = msgdef.split(MSGDEF_SEPARATOR, 1)[0]
    for raw_line in root.splitlines():
        line = raw_line.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        if "=" in line or len(words) < 2:  # a constant, not a field
            continue
        return words[0] in _STAMP_TYPES
    return False
