"""ROS 2 message definitions and QoS profiles in the forms rosbag2 stores them.

- `full_text(type_name)`: the `ros2msg` schema text rosbag2 (Jazzy, `LocalMessageDefinitionSource`)
  writes for a type: the root `.msg` file as shipped in `share/<pkg>/msg/`, then every dependency,
  depth first, each package's field types in sorted order and each type once: a newline, a line of
  80 `=`, a line `MSG: <pkg>/<Type>`, and that type's `.msg` text. Field types are found the way
  rosbag2 finds them (the first word of a line; primitive types skipped; an unqualified name is in
  the same package).
- `type_hash(type_name)`: the type's `RIHS01_...` hash, from the `.json` beside the `.msg`.
- `qos_to_dict(profile)` / `qos_profiles_yaml(profiles)` / `qos_from_dict(mapping)`: an rclpy
  `QoSProfile` as a rosbag2 version-9 offered-QoS entry (enum names such as `reliable`, durations as
  `{sec, nsec}`, infinity as `{sec: 9223372036, nsec: 854775807}`) and back.
- `message_class(type_name)`: the Python class of `pkg/msg/Type`, or LookupError saying why not.
"""
import functools
import importlib
import json
import os
import re

import yaml

DELIMITER = "=" * 80 + "\n"

# rosbag2_cpp local_message_definition_source.cpp: the first word of a line, with an optional
# array suffix, followed by white space.
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string"})
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")

# The "infinity" Fast DDS reported before RMW_DURATION_INFINITE (rosbag2 qos.cpp maps it too); every
# duration at or above it is taken as infinite.
_FOXY_FASTRTPS_INFINITE_NS = 0x7FFFFFFF * 1_000_000_000 + 0xFFFFFFFF


def split_type(type_name):
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'msg', 'Type'); ValueError for anything else."""
    match = _TYPE_NAME.match(str(type_name))
    if not match:
        raise ValueError(f"not a ROS message type name: {type_name!r} (expected pkg/msg/Type)")
    package, namespace, name = match.groups()
    return package, namespace or "msg", name


def _share_dirs():
    return [entry for entry in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if entry]


def _definition_file(package, namespace, name, extension):
    """The path of share/<pkg>/<namespace>/<name><extension> under the first ament prefix that holds
    the package (like ament_index_cpp::get_package_share_directory)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        share = get_package_share_directory(package)
    except (PackageNotFoundError, ValueError, LookupError):
        raise LookupError(f"package {package!r} is not in the ament index (AMENT_PREFIX_PATH="
                          f"{os.pathsep.join(_share_dirs()) or '<unset>'})") from None
    path = os.path.join(share, namespace, name + extension)
    if not os.path.isfile(path):
        raise LookupError(f"no definition file {path}")
    return path


@functools.lru_cache(maxsize=None)
def _msg_text(package, namespace, name):
    path = _definition_file(package, namespace, name, ".msg")
    with open(path, "r", encoding="utf-8", newline="") as handle:
        return handle.read()


def _dependencies(text, package):
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        found.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(found)


@functools.lru_cache(maxsize=None)
def full_text(type_name):
    """The rosbag2 `ros2msg` definition text of `type_name` ('pkg/msg/Type'); LookupError if a
    definition file is missing."""
    seen = set()

    def append(identifier, depth):
        if depth <= 0:
            raise LookupError(f"reached the maximum recursion depth resolving {type_name}")
        package, namespace, name = split_type(identifier)
        text = _msg_text(package, namespace, name)
        result = text
        for dependency in _dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                result += "\n" + DELIMITER + f"MSG: {dependency}\n" + append(dependency, depth - 1)
        return result

    return append(type_name, 50)


@functools.lru_cache(maxsize=None)
def type_hash(type_name):
    """The type's RIHS01 hash string ('' if the package ships no .json for it)."""
    package, namespace, name = split_type(type_name)
    try:
        path = _definition_file(package, namespace, name, ".json")
        with open(path, "r", encoding="utf-8") as handle:
            document = json.load(handle)
    except (LookupError, OSError, ValueError):
        return ""
    canonical = f"{package}/{namespace}/{name}"
    for entry in document.get("type_hashes", ()):
        if entry.get("type_name") == canonical:
            return str(entry.get("hash_string", ""))
    return ""


def message_class(type_name):
    """The rclpy message class of 'pkg/msg/Type'; LookupError naming the type and why not."""
    package, namespace, name = split_type(type_name)
    try:
        module = importlib.import_module(f"{package}.{namespace}")
    except ImportError as error:
        raise LookupError(f"type {type_name}: Python package {package}.{namespace} is not "
                          f"installed ({error})") from None
    cls = getattr(module, name, None)
    if cls is None:
        raise LookupError(f"type {type_name}: {package}.{namespace} has no type {name}")
    return cls


def type_name_of(msg_or_class):
    """'pkg/msg/Type' of a message instance or class."""
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    package, namespace = cls.__module__.split(".")[:2]
    return f"{package}/{namespace}/{cls.__name__}"


# ---- QoS ------------------------------------------------------------------------------------
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
                4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
               4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown",
               5: "best_available"}


def _duration(value):
    ns = max(0, int(value.nanoseconds) if hasattr(value, "nanoseconds") else int(value))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_to_dict(profile):
    """An rclpy QoSProfile as rosbag2 (metadata version 9) writes an offered profile."""
    return {
        "history": _HISTORY.get(int(profile.history), "unknown"),
        "depth": int(profile.depth),
        "reliability": _RELIABILITY.get(int(profile.reliability), "unknown"),
        "durability": _DURABILITY.get(int(profile.durability), "unknown"),
        "deadline": _duration(profile.deadline),
        "lifespan": _duration(profile.lifespan),
        "liveliness": _LIVELINESS.get(int(profile.liveliness), "unknown"),
        "liveliness_lease_duration": _duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def qos_profiles_yaml(profiles):
    """The `offered_qos_profiles` channel metadata string: a YAML list of profile mappings ('' for
    none, as rosbag2 writes an empty list)."""
    dicts = [p if isinstance(p, dict) else qos_to_dict(p) for p in profiles]
    if not dicts:
        return ""
    return yaml.safe_dump(dicts, default_flow_style=False, sort_keys=False).strip()


def _enum_value(table, value, what):
    if isinstance(value, bool):
        raise ValueError(f"QoS {what}: {value!r}")
    if isinstance(value, int):
        return value
    text = str(value).strip().lower()
    for number, name in table.items():
        if name == text:
            return number
    raise ValueError(f"QoS {what}: unknown value {value!r}; known: {', '.join(table.values())}")


def _ns(mapping, what):
    if mapping is None:
        return 0
    try:
        return int(mapping["sec"]) * 1_000_000_000 + int(mapping["nsec"])
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"QoS {what}: {mapping!r} is not {{sec, nsec}}") from None


def qos_from_dict(mapping):
    """An rclpy QoSProfile from a recorded offered profile (version 9 names or the integers of
    older versions); infinite durations become rclpy's defaults. ValueError naming the field."""
    from rclpy.duration import Duration
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                           ReliabilityPolicy)

    if not isinstance(mapping, dict):
        raise ValueError(f"QoS profile {mapping!r} is not a mapping")
    history = HistoryPolicy(_enum_value(_HISTORY, mapping.get("history", "keep_last"), "history"))
    if history in (HistoryPolicy.SYSTEM_DEFAULT, HistoryPolicy.UNKNOWN):
        history = HistoryPolicy.KEEP_LAST
    depth = int(mapping.get("depth", 10) or 10)
    kwargs = dict(history=history, depth=max(1, depth))
    reliability = ReliabilityPolicy(_enum_value(
        _RELIABILITY, mapping.get("reliability", "reliable"), "reliability"))
    durability = DurabilityPolicy(_enum_value(_DURABILITY, mapping.get("durability", "volatile"),
                                              "durability"))
    liveliness = LivelinessPolicy(_enum_value(_LIVELINESS, mapping.get("liveliness",
                                                                       "system_default"),
                                              "liveliness"))
    # unknown / best-available / system-default offers leave rclpy's default in place
    if reliability in (ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT):
        kwargs["reliability"] = reliability
    if durability in (DurabilityPolicy.TRANSIENT_LOCAL, DurabilityPolicy.VOLATILE):
        kwargs["durability"] = durability
    if liveliness in (LivelinessPolicy.AUTOMATIC, LivelinessPolicy.MANUAL_BY_TOPIC):
        kwargs["liveliness"] = liveliness
    for name in ("deadline", "lifespan", "liveliness_lease_duration"):
        ns = _ns(mapping.get(name), name)
        if 0 < ns < _FOXY_FASTRTPS_INFINITE_NS:  # finite (infinity is rclpy's default)
            kwargs[name] = Duration(nanoseconds=ns)
    kwargs["avoid_ros_namespace_conventions"] = bool(mapping.get("avoid_ros_namespace_conventions",
                                                                 False))
    return QoSProfile(**kwargs)


def parse_qos_profiles(text):
    """The list of profile mappings in an `offered_qos_profiles` value (YAML string or list)."""
    if isinstance(text, list):
        return text
    if not text or not str(text).strip():
        return []
    try:
        loaded = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ValueError(f"offered_qos_profiles is not YAML: {error}") from None
    if loaded is None:
        return []
    if not isinstance(loaded, list):
        raise ValueError(f"offered_qos_profiles is not a list: {loaded!r}")
    return loaded
