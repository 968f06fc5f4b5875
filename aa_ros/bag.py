"""Record ROS 2 messages into rosbag2 bags with mcap storage, and read them back.

A bag written by :class:`BagWriter` is a rosbag2 directory::

    <name>/
        metadata.yaml      rosbag2 metadata, version 9 (what ROS 2 Jazzy's rosbag2 writes)
        <name>_0.mcap      mcap, profile "ros2", CDR messages, "ros2msg" schemas

so ``ros2 bag info/play``, Foxglove and the independent ``rosbags`` reader
open it without our packages installed: every schema carries the complete
message definition (the type's ``.msg`` text followed by each transitive
dependency after an 80 ``=`` delimiter and a ``MSG: pkg/Name`` line), exactly
as rosbag2's ``LocalMessageDefinitionSource`` builds it.

Metadata
--------
``metadata.yaml`` follows rosbag2's ``YAML::convert<BagMetadata>::encode``
(ros2/rosbag2@jazzy, ``rosbag2_storage/include/rosbag2_storage/yaml.hpp``) at
version 9: each topic's ``offered_qos_profiles`` is a YAML list of profile
maps whose policies are names (``keep_last``, ``reliable``,
``transient_local``; ``rosbag2_storage/src/rosbag2_storage/qos.cpp``), and
``ros_distro`` says ``jazzy``. The mcap channels carry the same profiles as
YAML text, and a closed bag ends with the ``rosbag2`` metadata record
(``serialized_metadata``) that Jazzy's mcap plugin writes. Older bags (v4 to
v8, QoS as a YAML string with enum numbers) are still read: :func:`read_messages`
needs only the file list, and :func:`qos_profiles` parses both encodings.

Crash safety
------------
Each message is written as its own mcap chunk, the file is flushed and
``fsync``-ed, and ``metadata.yaml`` is rewritten (atomically, via rename)
after every :meth:`BagWriter.write`. A process killed mid-run therefore leaves
every completed message on disk and a metadata file that counts them; only
the mcap summary section and footer (written by :meth:`BagWriter.close`) are
missing. The price is one ``fsync`` per message, which suits the low-rate
topics we record (candidate banks, markers); pass ``fsync=False`` for
high-rate streams if surviving a power loss (rather than a process kill)
is not needed.

Payloads
--------
Messages are CDR from ``rclpy.serialization.serialize_message``, cut to their
exact encoded length: Jazzy's ``rmw_serialize`` appends a few uninitialised
bytes, which strict readers (``rosbags``) reject (see ``_serialize``).

Reading bags of an older message version
----------------------------------------
A type that has gained fields at its end since a bag was recorded (the bag's
schema lists a strict prefix of the installed type's fields) is still read:
the recorded CDR lacks the new fields' bytes, so :func:`read_messages` gives
them their defaults (empty sequences and strings, zeros). This holds for the
recorded type itself and for the types nested in it (``CandidateParams``
inside ``ActionCandidate`` inside ``CandidateBank``): a nested type's missing
fields shift every later byte, so such a message is decoded field by field
from its recorded schema (``_CdrReader``). Any other change of a type is not
bridged.

Reading a bag without footer
----------------------------
mcap's indexed reader needs the footer, and so do ``rosbags`` and Foxglove's
fast path. :func:`read_messages` detects the missing footer and falls back to
a sequential scan of the data section (the same idea as mcap's
``NonSeekingReader``) that stops at the last complete record, so a truncated
file yields every message that was fully written. To turn such a file into a
normal, indexed bag for other tools, use the mcap CLI (``mcap recover
in.mcap -o out.mcap``) or ``ros2 bag reindex``.
"""

from __future__ import annotations

import errno
import importlib
import importlib.util
import json
import logging
import os
import pathlib
import struct
import sys
import threading
import time
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any, BinaryIO

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer
from rclpy.serialization import deserialize_message, serialize_message
from rosidl_parser import definition as idl

if TYPE_CHECKING:
    from collections.abc import Iterable, Iterator

    from rclpy.time import Time

__all__ = [
    "BagWriter",
    "message_definition",
    "offered_qos_yaml",
    "qos_profiles",
    "read_messages",
    "topic_name",
]

_LOG = logging.getLogger(__name__)

#: Written into the mcap header so a bag says which code produced it.
LIBRARY = f"aa_ros.bag (AnnotateAnything); {LIBRARY_IDENTIFIER}"

#: rosbag2 metadata version: 9 is what Jazzy's rosbag2 writes (``BagMetadata::version``
#: in rosbag2_storage/bag_metadata.hpp); it changed offered QoS from a YAML string with
#: enum numbers (v4-v8) to a YAML list with policy names.
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"

_MCAP_MAGIC = b"\x89MCAP0\r\n"
# Footer record: opcode, uint64 length (20), summary_start, summary_offset_start, crc.
_FOOTER_PREFIX = struct.pack("<BQ", Opcode.FOOTER, 20)
_FOOTER_AND_MAGIC_SIZE = 9 + 20 + len(_MCAP_MAGIC)

_DELIMITER = "=" * 80 + "\n"
# rosbag2 refuses deeper nesting too; real definitions are a handful of levels deep.
_MAX_DEFINITION_DEPTH = 50

# Types that need no definition of their own (rosidl primitives).
_PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char",
    "float32", "float64",
    "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
    "string", "wstring",
})

# RMW_DURATION_INFINITE; rosbag2 splits it into sec/nsec like any other duration.
_INFINITE_NS = 2**63 - 1


# --------------------------------------------------------------------------- #
# Type names and message definitions
# --------------------------------------------------------------------------- #

def _split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Name`` (or legacy ``pkg/Name``) into its three parts.

    Raises
    ------
    ValueError
        If ``type_name`` is not a ROS interface type name.
    """
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(p and (p[0].isalpha()) and p.replace("_", "a").isalnum()
                                  for p in parts):
        raise ValueError(f"not a ROS 2 type name (expected 'pkg/msg/Name'): {type_name!r}")
    return parts[0], parts[1], parts[2]


def _type_name_of(msg: Any) -> str:
    """``pkg/msg/Name`` of an rclpy message instance, derived from its class."""
    cls = type(msg)
    # Generated classes live in e.g. ``geometry_msgs.msg._pose`` and carry this classmethod.
    module_parts = cls.__module__.split(".")
    if len(module_parts) < 2 or not hasattr(cls, "get_fields_and_field_types"):
        raise TypeError(f"{cls.__module__}.{cls.__qualname__} is not a ROS 2 message class")
    return f"{module_parts[0]}/{module_parts[1]}/{cls.__name__}"


@lru_cache(maxsize=None)
def _share_dirs(pkg: str) -> tuple[pathlib.Path, ...]:
    """Candidate ``share/<pkg>`` directories, most trustworthy first."""
    candidates: list[pathlib.Path] = []
    # 1. The prefix the Python package was imported from: its .msg files describe
    #    exactly the classes we serialize with, even when several installs coexist.
    try:
        spec = importlib.util.find_spec(pkg)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.submodule_search_locations:
        for location in spec.submodule_search_locations:
            # <prefix>/lib/pythonX.Y/{site,dist}-packages/<pkg>
            parents = pathlib.Path(location).resolve().parents
            if len(parents) > 3:
                candidates.append(parents[3] / "share" / pkg)
    # 2. The ament index, which is what rosbag2 itself consults.
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(pathlib.Path(get_package_share_directory(pkg)))
    except Exception:  # noqa: BLE001 - unset AMENT_PREFIX_PATH, unknown package, no ament
        pass
    # 3. The interpreter prefix, where the PyPI ROS wheels install share/.
    candidates.append(pathlib.Path(sys.prefix) / "share" / pkg)
    return tuple(dict.fromkeys(candidates))


@lru_cache(maxsize=None)
def _interface_file(pkg: str, iface: str, name: str, suffix: str) -> pathlib.Path:
    for share in _share_dirs(pkg):
        candidate = share / iface / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    searched = ", ".join(str(d / iface) for d in _share_dirs(pkg))
    raise LookupError(f"no {name}{suffix} for {pkg}/{iface} (searched {searched})")


def _has_msg(pkg: str, name: str) -> bool:
    try:
        _interface_file(pkg, "msg", name, ".msg")
    except LookupError:
        return False
    return True


@lru_cache(maxsize=None)
def _msg_text(pkg: str, iface: str, name: str) -> str:
    return _interface_file(pkg, iface, name, ".msg").read_text(encoding="utf-8")


def _msg_dependencies(text: str, pkg: str) -> set[str]:
    """Non-primitive field types of a ``.msg`` text, as ``pkg/Name``.

    Every non-comment line starts with its type, whether it declares a field
    (``Type name``, ``Type name default``) or a constant (``type NAME=value``,
    whose type is always primitive), so only the first token matters.
    """
    dependencies: set[str] = set()
    for raw_line in text.splitlines():
        line = raw_line.strip()
        if not line or line.startswith("#"):
            continue
        token = line.split(None, 1)[0]
        base = token.split("[", 1)[0]      # Type[], Type[N], Type[<=N]
        base = base.split("<=", 1)[0]      # string<=N
        if base in _PRIMITIVE_TYPES:
            continue
        parts = base.split("/")
        if len(parts) == 1:
            # A bare ``Header`` means std_msgs/Header (ROS 1 convention kept by
            # many .msg files) unless the package defines its own Header.
            if base == "Header" and not _has_msg(pkg, "Header"):
                dependencies.add("std_msgs/Header")
            else:
                dependencies.add(f"{pkg}/{base}")
        elif len(parts) == 2:
            dependencies.add(base)
        elif len(parts) == 3 and parts[1] == "msg":
            dependencies.add(f"{parts[0]}/{parts[2]}")
        else:
            raise ValueError(f"cannot parse field type {token!r} in a {pkg} message")
    return dependencies


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """Complete ``ros2msg`` definition of a message type, as stored in mcap schemas.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Name`` (``pkg/Name`` is accepted too).

    Returns
    -------
    str
        The type's ``.msg`` text, then for every transitive dependency (each
        once, depth first, dependencies of a type in sorted order, like
        rosbag2) a newline, a line of 80 ``=``, a line ``MSG: pkg/Name`` and
        that type's ``.msg`` text.

    Raises
    ------
    LookupError
        If a ``.msg`` file (of the type or a dependency) is not installed.
    ValueError
        If ``type_name`` or a field type cannot be parsed.
    """
    pkg, iface, name = _split_type_name(type_name)
    seen: set[str] = set()

    def append(pkg: str, iface: str, name: str, depth: int) -> str:
        if depth <= 0:
            raise ValueError(f"message definition of {type_name} nests too deeply")
        text = _msg_text(pkg, iface, name)
        result = text
        for dependency in sorted(_msg_dependencies(text, pkg)):
            if dependency in seen:
                continue
            seen.add(dependency)
            dep_pkg, dep_name = dependency.split("/")
            result += "\n" + _DELIMITER + f"MSG: {dependency}\n"
            result += append(dep_pkg, "msg", dep_name, depth - 1)
        return result

    return append(pkg, iface, name, _MAX_DEFINITION_DEPTH)


@lru_cache(maxsize=None)
def _type_description_hash(type_name: str) -> str:
    """RIHS01 hash rosidl generated for the type, or ``""`` if unavailable.

    rosidl installs ``share/<pkg>/msg/<Name>.json`` next to the ``.msg``; its
    first ``type_hashes`` entry is the hash the type support (and therefore
    rosbag2) reports.
    """
    pkg, iface, name = _split_type_name(type_name)
    full_name = f"{pkg}/{iface}/{name}"
    try:
        path = _interface_file(pkg, iface, name, ".json")
        data = json.loads(path.read_text(encoding="utf-8"))
        for entry in data.get("type_hashes", []):
            if entry.get("type_name") == full_name:
                return str(entry["hash_string"])
    except (LookupError, OSError, ValueError, KeyError, TypeError, AttributeError):
        pass
    return ""


@lru_cache(maxsize=None)
def _message_class(type_name: str) -> type:
    """Import the rclpy message class for ``pkg/msg/Name``."""
    pkg, iface, name = _split_type_name(type_name)
    try:
        from rosidl_runtime_py.utilities import get_message
    except ImportError:
        get_message = None
    if get_message is not None:
        return get_message(f"{pkg}/{iface}/{name}")
    return getattr(importlib.import_module(f"{pkg}.{iface}"), name)


# rmw's policy enums by number, named as rmw's qos_string_conversions.c names them
# (rosbag2 v9 writes the names; v4-v8 wrote the numbers). rclpy's enums share the numbers.
_POLICY_NAMES = {
    "history": {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"},
    "reliability": {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
                    4: "best_available"},
    "durability": {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
                   4: "best_available"},
    "liveliness": {0: "system_default", 1: "automatic", 2: "manual_by_node", 3: "manual_by_topic",
                   4: "unknown", 5: "best_available"},
}
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


def _policy_name(policy: str, value: Any) -> str:
    """The v9 name of a policy given as a number (v4-v8), an rclpy enum or a name."""
    names = _POLICY_NAMES[policy]
    if isinstance(value, str) and not value.lstrip("-").isdigit():
        name = value.lower()
        if name not in names.values():
            raise ValueError(f"unknown {policy} policy {value!r} (one of {', '.join(names.values())})")
        return name
    try:
        return names[int(value)]
    except (KeyError, ValueError, TypeError):
        raise ValueError(f"unknown {policy} policy {value!r}") from None


def _duration_map(value: Any) -> dict:
    """``{"sec", "nsec"}`` of an rclpy Duration, nanoseconds or an already split map."""
    if isinstance(value, dict):
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    ns = min(int(getattr(value, "nanoseconds", value)), _INFINITE_NS)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_profiles(profiles: Any) -> list[dict]:
    """Offered QoS as the list of rosbag2 v9 profile maps (the keys rosbag2 writes, in its order).

    Parameters
    ----------
    profiles : QoSProfile, iterable of QoSProfile or of profile maps, or str
        Publishers' offered QoS: rclpy profiles, or what a bag stored (a v4-v8
        YAML string with enum numbers, or v9 maps with policy names). ``""``
        and ``None`` mean none.

    Returns
    -------
    list of dict
        ``history, depth, reliability, durability, deadline, lifespan,
        liveliness, liveliness_lease_duration, avoid_ros_namespace_conventions``
        with policy names and ``{"sec", "nsec"}`` durations, as in
        ``YAML::convert<rclcpp::QoS>::encode`` (rosbag2_storage/src/rosbag2_storage/qos.cpp).

    Raises
    ------
    ValueError
        A profile that is not valid YAML, lacks a key or names an unknown policy.
    """
    if profiles is None or (isinstance(profiles, str) and not profiles.strip()):
        return []
    if isinstance(profiles, str):
        import yaml

        try:
            profiles = yaml.safe_load(profiles)
        except yaml.YAMLError as exc:
            raise ValueError(f"offered_qos_profiles is not YAML: {exc}") from None
        if profiles is None:
            return []
        if not isinstance(profiles, list):
            raise ValueError(f"offered_qos_profiles must be a list of profiles, got {profiles!r}")
    elif hasattr(profiles, "depth"):
        profiles = [profiles]
    out = []
    for p in profiles:
        get = p.get if isinstance(p, dict) else lambda key, p=p: getattr(p, key)
        try:
            out.append({
                "history": _policy_name("history", get("history")),
                "depth": int(get("depth")),
                "reliability": _policy_name("reliability", get("reliability")),
                "durability": _policy_name("durability", get("durability")),
                "deadline": _duration_map(get("deadline")),
                "lifespan": _duration_map(get("lifespan")),
                "liveliness": _policy_name("liveliness", get("liveliness")),
                "liveliness_lease_duration": _duration_map(get("liveliness_lease_duration")),
                "avoid_ros_namespace_conventions": bool(get("avoid_ros_namespace_conventions")),
            })
        except (KeyError, AttributeError, TypeError) as exc:
            raise ValueError(f"offered QoS profile {p!r} lacks {exc}") from None
    return out


def _qos_lines(profiles: list[dict], indent: str) -> list[str]:
    """Block-style YAML of v9 profile maps, ``indent`` before every line."""
    if not profiles:
        return []
    lines: list[str] = []
    for qos in profiles:
        first = True
        for key, value in qos.items():
            lead = indent + ("- " if first else "  ")
            first = False
            if key in _DURATIONS:
                lines += [f"{lead}{key}:", f"{indent}    sec: {value['sec']}",
                          f"{indent}    nsec: {value['nsec']}"]
            elif isinstance(value, bool):
                lines.append(f"{lead}{key}: {'true' if value else 'false'}")
            else:
                lines.append(f"{lead}{key}: {value}")
    return lines


def offered_qos_yaml(profiles: Any) -> str:
    """Offered QoS as the YAML text Jazzy's mcap plugin stores in a channel's metadata.

    Parameters
    ----------
    profiles : see :func:`qos_profiles`

    Returns
    -------
    str
        ``rosbag2_storage::serialize_rclcpp_qos_vector(profiles)`` (version 9):
        a YAML list of profile maps with policy names; ``"[]"`` for none.
    """
    profiles = qos_profiles(profiles)
    return "\n".join(_qos_lines(profiles, "")) if profiles else "[]"


# --------------------------------------------------------------------------- #
# Exact CDR length
# --------------------------------------------------------------------------- #

# Wire sizes (= alignments) of rosidl basic types in XCDR1, the encoding
# rmw_fastrtps uses for ROS 2 (encapsulation CDR_LE/CDR_BE).
_CDR_SIZES = {
    "boolean": 1, "octet": 1, "char": 1, "int8": 1, "uint8": 1,
    "int16": 2, "uint16": 2, "short": 2, "unsigned short": 2,
    "int32": 4, "uint32": 4, "long": 4, "unsigned long": 4, "float": 4,
    "int64": 8, "uint64": 8, "long long": 8, "unsigned long long": 8, "double": 8,
}
_CDR_HEADER = 4  # encapsulation kind + options; alignment counts from after it


class _UnsupportedCdr(Exception):
    """A type whose exact wire size we do not model (wchar, wstring, long double)."""


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size


def _cdr_field_end(slot: Any, value: Any, offset: int) -> int:
    if isinstance(slot, idl.BasicType):
        size = _CDR_SIZES.get(slot.typename)
        if size is None:
            raise _UnsupportedCdr(slot.typename)
        return _align(offset, size) + size
    if isinstance(slot, idl.AbstractWString):
        raise _UnsupportedCdr("wstring")
    if isinstance(slot, idl.AbstractString):
        # uint32 length including the terminating NUL, then the bytes and the NUL.
        return _align(offset, 4) + 4 + len(value.encode("utf-8")) + 1
    if isinstance(slot, idl.NamespacedType):
        return _cdr_struct_end(value, offset)
    if isinstance(slot, idl.AbstractNestedType):
        if isinstance(slot, idl.AbstractSequence):
            offset = _align(offset, 4) + 4  # uint32 element count
        element = slot.value_type
        count = len(value)
        if isinstance(element, idl.BasicType) and count:
            size = _CDR_SIZES.get(element.typename)
            if size is None:
                raise _UnsupportedCdr(element.typename)
            return _align(offset, size) + count * size
        for item in value:
            offset = _cdr_field_end(element, item, offset)
        return offset
    raise _UnsupportedCdr(type(slot).__name__)


def _cdr_struct_end(msg: Any, offset: int) -> int:
    cls = type(msg)
    names = list(cls.get_fields_and_field_types())
    if not names:
        # rosidl gives empty messages one uint8 (structure_needs_at_least_one_member).
        return offset + 1
    for name, slot in zip(names, cls.SLOT_TYPES):
        offset = _cdr_field_end(slot, getattr(msg, name), offset)
    return offset


def _serialize(msg: Any) -> bytes:
    """CDR bytes of ``msg``, exactly as long as the encoded message.

    ``rmw_serialize`` (rmw_fastrtps, Jazzy) reports the *estimated* maximum
    size as the buffer length, so ``serialize_message`` returns the message
    followed by a few bytes of uninitialised memory. ROS subscribers ignore
    them, but strict readers (``rosbags``) reject such records, and they leak
    heap contents into the bag, so cut them off at the computed CDR length.
    """
    data = serialize_message(msg)
    try:
        length = _CDR_HEADER + _cdr_struct_end(msg, 0)
    except _UnsupportedCdr as exc:
        _LOG.debug("keeping untrimmed CDR for %s (%s)", type(msg).__name__, exc)
        return data
    if length > len(data):
        # Our size model disagrees with the serializer: trust the serializer.
        _LOG.warning("CDR size model says %d bytes for a %d-byte %s; not trimming",
                     length, len(data), type(msg).__name__)
        return data
    return data[:length]


# --------------------------------------------------------------------------- #
# Writing
# --------------------------------------------------------------------------- #

@dataclass
class _Topic:
    name: str
    type_name: str
    channel_id: int
    offered_qos_profiles: list    # rosbag2 v9 profile maps (qos_profiles)
    type_description_hash: str
    count: int = 0


def _yaml_str(value: str) -> str:
    # A JSON string is a valid YAML double-quoted scalar, so this quotes
    # anything (newlines in QoS text, odd topic names) safely.
    return json.dumps(value, ensure_ascii=False)


class BagWriter:
    """Write rclpy messages into a new rosbag2 directory with mcap storage.

    Parameters
    ----------
    bag_dir : str or os.PathLike
        The bag directory to create. It may exist only if it is empty.
    compression : {"zstd", "lz4", "none"}, optional
        Chunk compression. Falls back to none if the codec is not installed.
    fsync : bool, optional
        ``fsync`` the mcap and metadata files after every message (default).
    qos_of : callable, optional
        ``qos_of(topic)`` gives the offered QoS recorded for a topic whose
        first :meth:`write` names none, so that ``ros2 bag play`` republishes
        it as it was published (latched banks stay latched).

    Raises
    ------
    FileExistsError
        If ``bag_dir`` exists and is not an empty directory.

    Notes
    -----
    Thread-safe: nodes with multi-threaded executors may share one writer.
    Use as a context manager, or call :meth:`close`; an unclosed bag stays
    readable with :func:`read_messages` (see the module docstring).
    """

    def __init__(self, bag_dir: str | os.PathLike, *, compression: str = "zstd",
                 fsync: bool = True, qos_of: Any = None) -> None:
        self.path = pathlib.Path(bag_dir)
        self._qos_of = qos_of
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise FileExistsError(errno.EEXIST, "refusing to overwrite existing bag",
                                  str(self.path))
        self.path.mkdir(parents=True, exist_ok=True)
        # resolve() so that "." or "out/" still give a real bag name.
        name = self.path.resolve().name
        self.mcap_path = self.path / f"{name}_0.mcap"
        self._metadata_path = self.path / "metadata.yaml"
        self._fsync = fsync
        self._lock = threading.Lock()
        self._topics: dict[str, _Topic] = {}
        self._schema_ids: dict[str, int] = {}
        self._message_count = 0
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._closed = False

        # "x": never clobber a file another writer created in the meantime.
        self._file: BinaryIO = open(self.mcap_path, "xb")  # noqa: SIM115 - closed in close()
        try:
            self._writer = Writer(self._file, compression=self._compression_type(compression))
            self._writer.start(profile="ros2", library=LIBRARY)
            self._writer.flush()
            self._sync_file()
            self._write_metadata()
        except BaseException:
            self._file.close()
            raise

    @staticmethod
    def _compression_type(compression: str) -> CompressionType:
        import mcap.writer as mcap_writer

        wanted = compression.lower()
        if wanted == "zstd" and getattr(mcap_writer, "zstandard", None) is not None:
            return CompressionType.ZSTD
        if wanted == "lz4" and getattr(mcap_writer, "lz4", None) is not None:
            return CompressionType.LZ4
        if wanted not in {"zstd", "lz4", "none", ""}:
            raise ValueError(f"unknown compression {compression!r}")
        if wanted not in {"none", ""}:
            _LOG.warning("%s not installed; writing uncompressed chunks", wanted)
        return CompressionType.NONE

    # -- public API --------------------------------------------------------

    def write(self, topic: str, msg: Any, stamp_ns: int | Time | None = None, *,
              offered_qos_profiles: Any = "") -> None:
        """Append one message and make it durable.

        Parameters
        ----------
        topic : str
            Topic name, e.g. ``/aa/candidate_banks``; a relative name is recorded from the
            root namespace (:func:`topic_name`).
        msg : rclpy message
            Any generated message instance; its type (``pkg/msg/Name``) is
            taken from the class and must not change for a topic.
        stamp_ns : int or rclpy.time.Time, optional
            Log time in nanoseconds; defaults to the wall clock now. Pass the
            node clock's time when recording under sim time.
        offered_qos_profiles : QoSProfile, list of QoSProfile or str, optional
            Used only when the topic is first seen; see :func:`qos_profiles`.
            ``""`` (default): what ``qos_of`` gives for the topic, else none.

        Raises
        ------
        ValueError
            If the writer is closed, ``stamp_ns`` is negative or the QoS is malformed.
        TypeError
            If ``msg`` is not a message or its type differs from the topic's.
        """
        self.write_many([(topic, msg, stamp_ns)], offered_qos_profiles=offered_qos_profiles)

    def write_many(self, messages: Iterable[tuple[str, Any, int | Time | None]], *,
                   offered_qos_profiles: Any = "") -> None:
        """Append several messages as one chunk, made durable together.

        For streams (joint states of an episode) where a flush, ``fsync`` and
        metadata rewrite per message would cost more than the recording: a
        kill during the call loses all of ``messages`` or none.

        Parameters
        ----------
        messages : iterable of (topic, msg, stamp_ns)
            As :meth:`write` takes them.
        offered_qos_profiles : see :meth:`write`
            For every topic among ``messages`` seen for the first time.
        """
        prepared = []
        for topic, msg, stamp_ns in messages:
            topic = topic_name(topic)
            type_name = _type_name_of(msg)  # first: a TypeError for what is not a message at all
            # Serialize outside the lock: it is the expensive part and needs no shared state.
            data = _serialize(msg)
            # Accept rclpy.time.Time too, which is what node.get_clock().now() returns.
            stamp = time.time_ns() if stamp_ns is None else int(getattr(stamp_ns, "nanoseconds",
                                                                        stamp_ns))
            if stamp < 0:
                raise ValueError(f"stamp_ns must be >= 0, got {stamp}")
            prepared.append((topic, type_name, data, stamp))
        if not prepared:
            return
        given = not (isinstance(offered_qos_profiles, str) and offered_qos_profiles == "")
        profiles = qos_profiles(offered_qos_profiles) if given else None

        with self._lock:
            if self._closed:
                raise ValueError(f"write to closed BagWriter ({self.path})")
            for topic, type_name, data, stamp in prepared:
                info = self._topics.get(topic)
                if info is None:
                    offered = profiles
                    if offered is None:
                        offered = qos_profiles(self._qos_of(topic)) if self._qos_of is not None else []
                    info = self._add_topic(topic, type_name, offered)
                elif info.type_name != type_name:
                    raise TypeError(f"topic {topic!r} is recorded as {info.type_name}, "
                                    f"got a {type_name}")
                self._writer.add_message(
                    channel_id=info.channel_id,
                    log_time=stamp,
                    publish_time=stamp,
                    data=data,
                    sequence=info.count & 0xFFFFFFFF,
                )
                info.count += 1
                self._message_count += 1
                self._start_ns = stamp if self._start_ns is None else min(self._start_ns, stamp)
                self._end_ns = stamp if self._end_ns is None else max(self._end_ns, stamp)
            # flush() closes the chunk, so these messages are self-contained on disk.
            self._writer.flush()
            self._sync_file()
            self._write_metadata()

    def close(self) -> None:
        """Write the mcap summary and footer and the final ``metadata.yaml``.

        Idempotent.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                # What Jazzy's mcap plugin writes at the end (MCAPStorage::update_metadata), so
                # that rosbag2 reading the mcap file alone knows its metadata version.
                self._writer.add_metadata("rosbag2", {"serialized_metadata": self._metadata_text(
                    wrapped=False)})
                self._writer.finish()
                self._file.flush()
                self._sync_file()
            finally:
                self._file.close()
            self._write_metadata()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def message_count(self) -> int:
        """Number of messages written so far."""
        return self._message_count

    # -- internals ---------------------------------------------------------

    def _add_topic(self, topic: str, type_name: str, offered_qos_profiles: list) -> _Topic:
        schema_id = self._schema_ids.get(type_name)
        if schema_id is None:
            try:
                definition = message_definition(type_name)
                encoding = "ros2msg"
            except (LookupError, ValueError, OSError) as exc:
                # Still record (playback works without it), but tools that
                # decode from the schema will not be able to read this topic.
                _LOG.warning("recording %s without message definition: %s", type_name, exc)
                definition, encoding = "", ""
            schema_id = self._writer.register_schema(
                name=type_name, encoding=encoding, data=definition.encode("utf-8"))
            self._schema_ids[type_name] = schema_id
        type_hash = _type_description_hash(type_name)
        channel_id = self._writer.register_channel(
            topic=topic,
            message_encoding="cdr",
            schema_id=schema_id,
            # The keys rosbag2's mcap plugin (Jazzy) writes.
            metadata={"offered_qos_profiles": offered_qos_yaml(offered_qos_profiles),
                      "topic_type_hash": type_hash},
        )
        info = _Topic(topic, type_name, channel_id, offered_qos_profiles, type_hash)
        self._topics[topic] = info
        return info

    def _sync_file(self) -> None:
        if self._fsync:
            os.fsync(self._file.fileno())

    def _metadata_text(self, wrapped: bool = True) -> str:
        """metadata.yaml (``wrapped``: under ``rosbag2_bagfile_information``) in rosbag2's
        key order (``YAML::convert<BagMetadata>::encode``, rosbag2_storage/yaml.hpp)."""
        start = self._start_ns if self._start_ns is not None else 0
        duration = (self._end_ns - start) if self._end_ns is not None else 0
        file_name = self.mcap_path.name
        lines = [
            f"version: {METADATA_VERSION}",
            "storage_identifier: mcap",
            "duration:",
            f"  nanoseconds: {duration}",
            "starting_time:",
            f"  nanoseconds_since_epoch: {start}",
            f"message_count: {self._message_count}",
        ]
        if self._topics:
            lines.append("topics_with_message_count:")
            for info in self._topics.values():
                qos_lines = _qos_lines(info.offered_qos_profiles, "        ")
                lines += [
                    "  - topic_metadata:",
                    f"      name: {_yaml_str(info.name)}",
                    f"      type: {_yaml_str(info.type_name)}",
                    "      serialization_format: cdr",
                    "      offered_qos_profiles:" + ("" if qos_lines else " []"),
                    *qos_lines,
                    f"      type_description_hash: {_yaml_str(info.type_description_hash)}",
                    f"    message_count: {info.count}",
                ]
        else:
            lines.append("topics_with_message_count: []")
        lines += [
            'compression_format: ""',
            'compression_mode: ""',
            "relative_file_paths:",
            f"  - {_yaml_str(file_name)}",
            "files:",
            f"  - path: {_yaml_str(file_name)}",
            "    starting_time:",
            f"      nanoseconds_since_epoch: {start}",
            "    duration:",
            f"      nanoseconds: {duration}",
            f"    message_count: {self._message_count}",
            "custom_data: ~",
            f"ros_distro: {ROS_DISTRO}",
        ]
        if wrapped:
            lines = ["rosbag2_bagfile_information:"] + ["  " + line for line in lines]
        return "\n".join(lines) + "\n"

    def _write_metadata(self) -> None:
        # Write-then-rename so a kill never leaves a half-written metadata.yaml.
        tmp = self.path / ".metadata.yaml.tmp"
        with open(tmp, "w", encoding="utf-8") as handle:
            handle.write(self._metadata_text())
            handle.flush()
            if self._fsync:
                os.fsync(handle.fileno())
        os.replace(tmp, self._metadata_path)


# --------------------------------------------------------------------------- #
# Reading
# --------------------------------------------------------------------------- #

def _bag_files(bag: pathlib.Path) -> list[pathlib.Path]:
    """The mcap files of a bag directory, in recording order."""
    metadata = bag / "metadata.yaml"
    if metadata.is_file():
        import yaml

        info = yaml.safe_load(metadata.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        # Old rosbag2 versions stored "<bag>/<file>"; only the name is meaningful.
        return [bag / pathlib.PurePath(p).name for p in info["relative_file_paths"]]

    # No metadata (e.g. copied out of a crashed recorder): take <name>_<index>.mcap in order.
    def split_index(path: pathlib.Path) -> tuple[int, str]:
        stem, _, index = path.stem.rpartition("_")
        return (int(index), stem) if index.isdigit() else (sys.maxsize, path.name)

    return sorted(bag.glob("*.mcap"), key=split_index)


def _has_footer(handle: BinaryIO, size: int) -> bool:
    if size < len(_MCAP_MAGIC) + _FOOTER_AND_MAGIC_SIZE:
        return False
    handle.seek(size - _FOOTER_AND_MAGIC_SIZE)
    tail = handle.read(_FOOTER_AND_MAGIC_SIZE)
    return tail.startswith(_FOOTER_PREFIX) and tail.endswith(_MCAP_MAGIC)


def _complete_prefix(handle: BinaryIO, size: int) -> int:
    """Byte length of the leading run of complete top-level mcap records."""
    position = len(_MCAP_MAGIC)
    while position + 9 <= size:
        handle.seek(position)
        opcode, length = struct.unpack("<BQ", handle.read(9))
        if position + 9 + length > size:
            break  # the record the writer was in the middle of
        position += 9 + length
        if opcode == Opcode.FOOTER:
            break
    return position


class _BoundedReader:
    """File view that ends at ``limit``, so a scan stops cleanly at a record edge."""

    def __init__(self, handle: BinaryIO, limit: int) -> None:
        self._handle = handle
        self._remaining = limit - handle.tell()

    def read(self, size: int = -1) -> bytes:
        if size is None or size < 0 or size > self._remaining:
            size = self._remaining
        data = self._handle.read(size)
        self._remaining -= len(data)
        return data


def _scan_records(handle: BinaryIO, size: int) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Sequentially read the messages of an mcap file lacking footer/summary."""
    handle.seek(0)
    magic = handle.read(len(_MCAP_MAGIC))
    if len(magic) < len(_MCAP_MAGIC):
        return  # killed before even the magic reached the disk: no messages
    if magic != _MCAP_MAGIC:
        raise McapError(f"not an mcap file (magic {magic!r})")
    end = _complete_prefix(handle, size)
    handle.seek(0)
    # validate_crcs: a chunk whose bytes are complete but wrong must not decode to garbage.
    reader = StreamReader(_BoundedReader(handle, end), validate_crcs=True)  # type: ignore[arg-type]
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    records = reader.records
    while True:
        try:
            record = next(records)
        except (StopIteration, EndOfFile):
            return
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                raise McapError(f"message on unknown channel {record.channel_id}")
            yield schemas.get(channel.schema_id), channel, record


def _iter_mcap(path: pathlib.Path, log_time_order: bool,
               ) -> Iterator[tuple[Schema | None, Channel, Message]]:
    with open(path, "rb") as handle:
        size = handle.seek(0, os.SEEK_END)
        indexed = _has_footer(handle, size)
        if indexed:
            handle.seek(0)
            reader = make_reader(handle)
            try:
                reader.get_summary()
            except (McapError, EndOfFile, struct.error, ValueError):
                indexed = False  # footer bytes present but summary unreadable: scan instead
        if indexed:
            yield from reader.iter_messages(log_time_order=log_time_order)
        elif log_time_order:
            # Stable sort: equal stamps keep their write order, as in the indexed path.
            yield from sorted(_scan_records(handle, size), key=lambda item: item[2].log_time)
        else:
            yield from _scan_records(handle, size)


def _own_fields(definition: str) -> tuple[tuple[str, str], ...]:
    """``(type, name)`` of each field of a ``ros2msg`` definition's own text (constants left out)."""
    own = definition.split("\n" + _DELIMITER, 1)[0]
    fields = []
    for raw_line in own.splitlines():
        parts = raw_line.split("#", 1)[0].split(None, 2)
        if len(parts) < 2 or "=" in parts[1] or (len(parts) == 3 and parts[2].startswith("=")):
            continue
        fields.append((parts[0], parts[1]))
    return tuple(fields)


@lru_cache(maxsize=None)
def _appended_fields(type_name: str, recorded: str) -> tuple[str, ...]:
    """Fields the installed ``type_name`` has after all of those of its ``recorded`` definition.

    Empty when the recorded fields are the installed ones, or are not a prefix of them.
    """
    try:
        now = _own_fields(message_definition(type_name))
    except (LookupError, ValueError):
        return ()
    then = _own_fields(recorded)
    if len(then) < len(now) and now[:len(then)] == then:
        return tuple(name for _, name in now[len(then):])
    return ()


@lru_cache(maxsize=None)
def _padding(cls: type) -> bytes:
    """Zeros that decode as the defaults of any trailing fields of ``cls`` (sequences and strings empty).

    A default message's encoding is at least as long as the zeros any of its
    fields need, short of alignment; twice that covers the alignment too. The
    deserializer ignores bytes it does not need.
    """
    return bytes(2 * len(_serialize(cls())) + 64)


# ros2msg primitive -> (struct code, wire size) in XCDR1
_PRIMITIVE_CDR = {
    "bool": ("?", 1), "byte": ("B", 1), "char": ("B", 1), "int8": ("b", 1), "uint8": ("B", 1),
    "int16": ("h", 2), "uint16": ("H", 2), "int32": ("i", 4), "uint32": ("I", 4),
    "int64": ("q", 8), "uint64": ("Q", 8), "float32": ("f", 4), "float64": ("d", 8),
}


def _definition_types(type_name: str, definition: str) -> dict[str, tuple[tuple[str, str], ...]]:
    """``{"pkg/Name": ((type, name), ...)}`` of a ``ros2msg`` definition and each of its ``MSG:`` sections."""
    pkg, _, name = _split_type_name(type_name)
    sections = definition.split("\n" + _DELIMITER)
    out = {f"{pkg}/{name}": _own_fields(sections[0])}
    for section in sections[1:]:
        head, _, text = section.partition("\n")
        if head.startswith("MSG: "):
            out[_short_type(head[len("MSG: "):].strip())] = _own_fields(text)
    return out


def _short_type(name: str) -> str:
    """``pkg/Name`` of ``pkg/Name`` or ``pkg/msg/Name``."""
    parts = name.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) == 3 else name


@lru_cache(maxsize=None)
def _nested_appended(type_name: str, recorded: str) -> bool:
    """True when some type nested in ``type_name`` has gained fields at its end since ``recorded``.

    Every recorded type must then list a prefix (or all) of its installed
    fields: any other difference is not bridged.
    """
    try:
        now = _definition_types(type_name, message_definition(type_name))
    except (LookupError, ValueError):
        return False
    then = _definition_types(type_name, recorded)
    pkg, _, name = _split_type_name(type_name)
    top = f"{pkg}/{name}"
    grown = False
    for kind, fields in then.items():
        installed = now.get(kind)
        if installed is None or installed[:len(fields)] != fields:
            return False
        grown |= kind != top and len(fields) < len(installed)
    return grown


class _CdrReader:
    """XCDR1 decoding of a message by its recorded definition, into the installed rclpy classes.

    A recorded type lists a prefix of the installed type's fields
    (:func:`_nested_appended`): those are read in their recorded order and the
    fields appended since keep the class defaults.
    """

    def __init__(self, data: bytes, types: dict):
        if len(data) < _CDR_HEADER or data[0] != 0 or data[1] not in (0, 1):
            raise ValueError("not a plain CDR payload (encapsulation CDR_BE or CDR_LE)")
        self.data, self.pos, self.types = data, _CDR_HEADER, types
        self.order = "<" if data[1] == 1 else ">"

    def _align(self, size: int) -> None:
        self.pos = _CDR_HEADER + _align(self.pos - _CDR_HEADER, size)

    def _scalars(self, code: str, size: int, count: int) -> tuple:
        if count:
            self._align(size)
        values = struct.unpack_from(f"{self.order}{count}{code}", self.data, self.pos)
        self.pos += count * size
        return values

    def _string(self) -> str:
        (n,) = self._scalars("I", 4, 1)
        text = self.data[self.pos:self.pos + max(n - 1, 0)].decode("utf-8")
        self.pos += n
        return text

    def message(self, type_name: str, msg: Any) -> Any:
        pkg = type_name.split("/")[0]
        fields = self.types[type_name]
        if not fields:
            self.pos += 1  # rosidl's structure_needs_at_least_one_member
            return msg
        classes = dict(zip(type(msg).get_fields_and_field_types(), type(msg).SLOT_TYPES))
        for kind, name in fields:
            base, _, rest = kind.partition("[")
            base = base.split("<=", 1)[0]
            if rest:
                size = rest.rstrip("]")
                count = int(size) if size and not size.startswith("<=") else self._scalars("I", 4, 1)[0]
                value = [self._value(base, pkg, classes[name].value_type) for _ in range(count)] \
                    if base not in _PRIMITIVE_CDR else list(self._scalars(*_PRIMITIVE_CDR[base], count))
            else:
                value = self._value(base, pkg, classes[name], getattr(msg, name))
            setattr(msg, name, _as_field(base, value))
        return msg

    def _value(self, base: str, pkg: str, slot: Any, current: Any = None) -> Any:
        if base in _PRIMITIVE_CDR:
            return self._scalars(*_PRIMITIVE_CDR[base], 1)[0]
        if base == "string":
            return self._string()
        if base == "wstring":
            raise ValueError("wstring fields are not bridged")
        nested = _nested_type(base, pkg)
        target = current if current is not None else _message_class(
            f"{slot.namespaces[0]}/{slot.namespaces[1]}/{slot.name}")()
        return self.message(nested, target)


def _nested_type(base: str, pkg: str) -> str:
    parts = base.split("/")
    if len(parts) == 1:
        return "std_msgs/Header" if base == "Header" and not _has_msg(pkg, "Header") else f"{pkg}/{base}"
    return f"{parts[0]}/{parts[-1]}"


def _as_field(base: str, value: Any) -> Any:
    # rclpy takes bytes for byte fields and one-character strings for char fields
    if base == "byte":
        return [bytes([v]) for v in value] if isinstance(value, list) else bytes([value])
    if base == "char":
        return [chr(v) for v in value] if isinstance(value, list) else chr(value)
    return value


def _deserialize(data: bytes, cls: type, schema: Schema) -> Any:
    recorded = schema.data.decode("utf-8", "replace")
    if _nested_appended(schema.name, recorded):
        # fields appended inside a nested type move every later byte: no padding at the end helps
        pkg, _, name = _split_type_name(schema.name)
        return _CdrReader(data, _definition_types(schema.name, recorded)).message(f"{pkg}/{name}", cls())
    added = _appended_fields(schema.name, recorded)
    if not added:
        return deserialize_message(data, cls)
    msg = deserialize_message(data + _padding(cls), cls)
    # zeros decode as zeros; a field declared with another default gets that default
    default = cls()
    for name in added:
        setattr(msg, name, getattr(default, name))
    return msg


def topic_name(topic: str) -> str:
    """The name a bag records ``topic`` under: relative names as resolved in the root namespace."""
    return topic if topic.startswith("/") else "/" + topic


def read_messages(bag: str | os.PathLike, *, topics: Iterable[str] | None = None,
                  log_time_order: bool = True) -> Iterator[tuple[str, str, int, Any]]:
    """Read and deserialize the messages of a bag, also when it was never closed.

    Parameters
    ----------
    bag : str or os.PathLike
        A rosbag2 directory (its ``metadata.yaml`` lists the files) or a
        single ``.mcap`` file.
    topics : iterable of str, optional
        Only yield these topics (relative names as :func:`topic_name` records them).
    log_time_order : bool, optional
        Yield in log-time order (default) rather than file order. For a file
        without footer this sorts in memory.

    Yields
    ------
    tuple of (str, str, int, object)
        ``(topic, "pkg/msg/Name", stamp_ns, message)`` with an rclpy message.

    Notes
    -----
    Files with a footer are read through their index; files without one (a
    killed writer, a copy cut short) are scanned sequentially up to the last
    complete record, so every fully written message is returned.
    """
    path = pathlib.Path(bag)
    files = _bag_files(path) if path.is_dir() else [path]
    wanted = None if topics is None else {topic_name(t) for t in topics}
    for file_path in files:
        for schema, channel, message in _iter_mcap(file_path, log_time_order):
            if wanted is not None and channel.topic not in wanted:
                continue
            if schema is None or not schema.name:
                raise ValueError(f"{file_path}: topic {channel.topic} has no schema; "
                                 "cannot tell its message type")
            if channel.message_encoding != "cdr":
                raise ValueError(f"{file_path}: topic {channel.topic} uses "
                                 f"{channel.message_encoding!r}, not cdr")
            cls = _message_class(schema.name)
            yield (channel.topic, schema.name, message.log_time, _deserialize(message.data, cls, schema))
