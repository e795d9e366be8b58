"""Message definitions and RIHS01 type hashes of the installed message packages.

The definition stored in a bag is the installed ``.msg`` text, byte for byte, as rosbag2's
``LocalMessageDefinitionSource`` concatenates it (rosbags' ``generate_msgdef`` would
regenerate it without comments, so it is not what ``ros2 bag record`` writes). rosbags
parses the text (:func:`rosbags.typesys.get_types_from_msg`) to find the nested types and
computes the RIHS01 hash from the parsed fields (``Typestore.hash_rihs01``): no hand-written
.msg grammar here, and types outside the Jazzy store hash too.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.msg import denormalize_msgtype, normalize_msgtype

from quad_bag.layout import MSGDEF_SEPARATOR, BagError

__all__ = [
    "definition_has_leading_stamp",
    "message_definition",
    "share_search_paths",
    "type_description_hash",
]

_STAMP_TYPES: Final = frozenset({"std_msgs/msg/Header", "builtin_interfaces/msg/Time"})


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


def _msg_file(msgtype: str, search: Sequence[Path] | None) -> Path:
    pkg, ns, name = _split_type(msgtype)
    prefixes = list(share_search_paths() if search is None else search)
    if search is None:
        # A package imported from elsewhere: <prefix>/lib/pythonX.Y/site-packages/<pkg>.
        spec = importlib.util.find_spec(pkg)
        if spec is not None and spec.origin:
            prefixes.append(Path(spec.origin).resolve().parents[4])
    for prefix in prefixes:
        candidate = prefix / "share" / pkg / ns / f"{name}.msg"
        if candidate.is_file():
            return candidate
    raise BagError(
        f"message definition of {msgtype}: expected share/{pkg}/{ns}/{name}.msg "
        f"under one of {[str(p) for p in prefixes]}, found none"
    )


@functools.lru_cache(maxsize=1024)
def _parse(text: str, msgtype: str) -> Any:
    """rosbags' parse of one .msg text (cached: the PEG parser takes ~10 ms a file)."""
    try:
        return get_types_from_msg(text, msgtype)[msgtype]
    except (TypesysError, KeyError) as exc:
        raise BagError(f"message definition of {msgtype}: expected .msg syntax: {exc}") from exc


def _nested_types(fields: Any) -> set[str]:
    """The message types parsed fields use (normalised ``pkg/msg/Type``)."""
    nested = set()
    for _, desc in fields[1]:
        kind, arg = desc[1][0] if desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE) else desc
        if kind == Nodetype.NAME:
            nested.add(str(arg))
    return nested


def _definition(msgtype: str, search: Sequence[Path] | None) -> tuple[str, dict[str, Any]]:
    """The concatenated definition and the parsed fields of every type in it."""
    root = normalize_msgtype("/".join(_split_type(msgtype)))
    types: dict[str, Any] = {}

    def expand(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message definition of {msgtype}: nesting deeper than 50 levels")
        text = _msg_file(name, search).read_text(encoding="utf-8")
        types[name] = _parse(text, name)
        out = text
        for dep in sorted(_nested_types(types[name])):
            if dep not in types:
                types[dep] = None  # claimed: written once, at its first use
                out += f"\n{MSGDEF_SEPARATOR}MSG: {denormalize_msgtype(dep)}\n"
                out += expand(dep, depth - 1)
        return out

    return expand(root, 50), types


def message_definition(msgtype: str, search: Sequence[Path] | None = None) -> str:
    """Full ``ros2msg`` definition of ``msgtype`` with every nested type, as rosbag2 writes it.

    The root .msg text, then for each dependency not yet written (depth first, in sorted
    order) a line of 80 ``=``, ``MSG: pkg/Type`` and that type's text.
    """
    return _definition(msgtype, search)[0]


def _idl_field(desc: Any) -> Any:
    """A parsed field as rosidl hashes it: .msg ``char`` is IDL ``uint8`` (rosidl_adapter).

    rosbags 0.11 hashes ``char`` as the IDL char type, which gives another RIHS01 than the
    installed type description for the five Jazzy types that use it (std_msgs/Char, the
    rmw_dds_common and service_msgs gids); the test over every installed type checks this.
    """
    kind, arg = desc
    if kind == Nodetype.BASE and arg[0] == "char":
        return (kind, ("uint8", arg[1]))
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        return (kind, (_idl_field(arg[0]), arg[1]))
    return desc


def type_description_hash(
    msgtype: str, search: Sequence[Path] | None = None, *, msgdef: str | None = None
) -> str:
    """RIHS01 hash of ``msgtype`` from its definition (the installed one by default).

    '' when the type is not installed and the caller gave no definition (rosbag2 then
    records an empty hash too).
    """
    root = normalize_msgtype("/".join(_split_type(msgtype)))
    try:
        types = _definition(root, search)[1] if msgdef is None else get_types_from_msg(msgdef, root)
    except BagError:
        return ""
    except TypesysError as exc:
        raise BagError(f"type hash of {msgtype}: expected .msg syntax: {exc}") from exc
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(
            {
                name: (consts, [(f, _idl_field(d)) for f, d in flds])
                for name, (consts, flds) in types.items()
            }
        )
        return store.hash_rihs01(root)
    except (TypesysError, KeyError) as exc:
        raise BagError(f"type hash of {msgtype}: expected a complete definition: {exc}") from exc


def definition_has_leading_stamp(msgdef: str, msgtype: str) -> bool:
    """Whether the first field of ``msgtype`` is a ``std_msgs/Header`` or a ``Time``.

    Then the CDR payload starts (after the 4-byte encapsulation) with int32 sec, uint32
    nanosec, which :func:`quad_msgs_py.cdr.leading_stamp_ns` reads without deserialising.
    """
    root = normalize_msgtype("/".join(_split_type(msgtype)))
    fields = _parse(msgdef.split("\n" + MSGDEF_SEPARATOR, 1)[0], root)[1]
    return bool(fields) and fields[0][1] in {(Nodetype.NAME, t) for t in _STAMP_TYPES}
