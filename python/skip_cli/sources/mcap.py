"""MCAP recordings: one ``.mcap`` file, or a folder of them with one episode per file
(SPEC section 7).

Files are episodes in natural order, named by their stem. A key is a topic and an optional
field path (``/joint_states``, ``/robot_state.ee_pose[0:3]``, see
:func:`skip_cli.selectors.split_topic`). Messages are taken in log-time order and flattened to
one row of numbers each:

- by schema name, whatever the encoding: ``sensor_msgs/JointState`` gives ``position``,
  ``geometry_msgs/PoseStamped`` and ``geometry_msgs/Pose`` give position xyz then orientation
  xyzw, ``std_msgs/Float64MultiArray`` (and the other ``std_msgs/*MultiArray``) give ``data``;
- otherwise a ROS 2 message (CDR, decoded from the ``ros2msg`` schema text in the file, no
  ROS install) gives its numeric fields in definition order, a JSON message its numeric
  leaves in document order (a field null in every message is no number, and left out; one
  null in some messages only is NaN, refused as non-finite), a protobuf
  message its numeric fields in field-number order, nested messages expanded in place.
  Booleans, strings, enums and bytes are not numbers (a ``uint8[]`` field that a rule or a
  field path chooses is: its bytes); time metadata (fields named
  ``header``, ``stamp`` or ``timestamp``, ``builtin_interfaces/Time``,
  ``google.protobuf.Timestamp``) is not a signal and is left out unless a field path
  selects it.

The actions default to the topic whose name ends in ``action`` or ``actions`` (an error
listing the topics where none does, or where several do). Every other selected topic is
aligned to the action messages' log times: each action message takes the latest message of
that topic at or before it; an action message with none before it is an input error. In a
folder every file must have the action topic of the first file and every selected topic, with
the same schemas; a file that differs is an input error naming it.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import struct
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skip_cli.exceptions import ParameterError, first_line, install_hint
from skip_cli.selectors import split_topic
from skip_cli.sources.base import (
    Array,
    EpisodeSignals,
    FilePerEpisode,
    KeySelection,
    SourceError,
    natural_sorted,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"
ACTION_SUFFIXES = ("action", "actions")
ENCODINGS = ("cdr", "json", "protobuf")
TIME_FIELDS = frozenset({"header", "stamp", "timestamp"})
"""Field names of time metadata, left out of the generic flattening."""
TIME_TYPES = frozenset(
    {
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "builtin_interfaces/Duration",
        "google.protobuf.Timestamp",
        "google.protobuf.Duration",
    }
)
WELL_KNOWN: dict[str, tuple[str, ...]] = {
    "sensor_msgs/JointState": ("position",),
    "geometry_msgs/PoseStamped": ("pose",),
    "geometry_msgs/Pose": (),
    "std_msgs/Float64MultiArray": ("data",),
    "std_msgs/Float32MultiArray": ("data",),
    "std_msgs/Int8MultiArray": ("data",),
    "std_msgs/Int16MultiArray": ("data",),
    "std_msgs/Int32MultiArray": ("data",),
    "std_msgs/Int64MultiArray": ("data",),
    "std_msgs/UInt8MultiArray": ("data",),
    "std_msgs/UInt16MultiArray": ("data",),
    "std_msgs/UInt32MultiArray": ("data",),
    "std_msgs/UInt64MultiArray": ("data",),
}
"""The field path that gives a well-known message type's signal (SPEC section 7)."""


def type_name(schema_name: str) -> str:
    """``sensor_msgs/msg/JointState`` -> ``sensor_msgs/JointState`` (ROS 2 spells both)."""
    parts = schema_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    return schema_name


def is_mcap_file(path: Path) -> bool:
    """True for a file that starts with the MCAP magic."""
    if not path.is_file():
        return False
    try:
        with path.open("rb") as f:
            return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:
        return False


def mcap_files(folder: Path) -> list[Path]:
    """The ``*.mcap`` files of a folder, in natural order of their names."""
    files = [p for p in folder.glob("*.mcap") if p.is_file()]
    return [folder / name for name in natural_sorted([p.name for p in files])]


# -- flattening ----------------------------------------------------------------------------


def _is_number(v: Any) -> bool:
    t = type(v)
    return t is float or t is int


def _ros_leaves(v: Any, out: list[float], top: bool = False) -> None:
    """Numeric leaves of a decoded ROS 2 value, in definition order (time metadata below the
    ``top`` value, the one a field path selected, is left out)."""
    t = type(v)
    if t is float or t is int:
        out.append(v)
    elif t is list or t is tuple:
        if v and all(type(x) is float for x in v):
            out.extend(v)
        else:
            for x in v:
                _ros_leaves(x, out)
    elif hasattr(v, "__slots__") and hasattr(v, "_type"):
        name = type_name(str(v._type))
        if name in TIME_TYPES and not top:
            return
        rule = WELL_KNOWN.get(name)
        if rule:
            _ros_leaves(_ros_get(v, rule), out)
            return
        for key in v.__slots__:
            if key not in TIME_FIELDS:
                _ros_leaves(getattr(v, key), out)
    # bool, str, bytes (uint8[] images) and None are not signals.


def _ros_get(v: Any, path: Iterable[str]) -> Any:
    for key in path:
        v = _child(v, key, lambda m: list(getattr(m, "__slots__", ())), getattr)
    return v


POSE_TYPES = frozenset({"geometry_msgs/PoseStamped", "geometry_msgs/Pose"})


def _json_pose(v: Any) -> Any:
    """A JSON pose as position x, y, z then orientation x, y, z, w whatever its key order
    (a missing or null one is NaN, refused as non-finite); anything else as it is."""
    if not (isinstance(v, dict) and isinstance(v.get("position"), dict)):
        return v
    position, orientation = v["position"], v.get("orientation")
    if not isinstance(orientation, dict):
        return v
    values = [position.get(k) for k in "xyz"] + [orientation.get(k) for k in "xyzw"]
    return [math.nan if x is None else x for x in values]


def _json_leaves(v: Any, out: list[float | None]) -> None:
    """Numeric leaves of a JSON value, in document order; a ``null`` holds its place as
    None (see :meth:`McapSource._stack`)."""
    t = type(v)
    if t is float or t is int:
        out.append(v)
    elif v is None:
        out.append(None)
    elif t is list:
        if v and all(type(x) is float for x in v):
            out.extend(v)
        else:
            for x in v:
                _json_leaves(x, out)
    elif t is dict:
        for key, x in v.items():
            if key not in TIME_FIELDS:
                _json_leaves(x, out)


_PROTO_FIELDS: dict[Any, list[tuple[str, int, bool, bool]]] = {}


def _proto_fields(descriptor: Any) -> list[tuple[str, int, bool, bool]]:
    """(name, kind, repeated, time) of a protobuf message's fields in field-number order;
    kind 0 = numeric, 1 = message, 2 = other (bool, enum, string, bytes)."""
    cached = _PROTO_FIELDS.get(descriptor)
    if cached is not None:
        return cached
    from google.protobuf.descriptor import FieldDescriptor as F

    numeric = {
        F.CPPTYPE_INT32,
        F.CPPTYPE_INT64,
        F.CPPTYPE_UINT32,
        F.CPPTYPE_UINT64,
        F.CPPTYPE_DOUBLE,
        F.CPPTYPE_FLOAT,
    }
    out = []
    for fd in sorted(descriptor.fields, key=lambda f: f.number):
        repeated = bool(
            fd.is_repeated if hasattr(fd, "is_repeated") else fd.label == F.LABEL_REPEATED
        )
        if fd.cpp_type == F.CPPTYPE_MESSAGE:
            time = fd.message_type.full_name in TIME_TYPES
            out.append((fd.name, 1, repeated, time or fd.name in TIME_FIELDS))
        else:
            kind = 0 if fd.cpp_type in numeric else 2
            out.append((fd.name, kind, repeated, fd.name in TIME_FIELDS))
    _PROTO_FIELDS[descriptor] = out
    return out


def _proto_leaves(m: Any, out: list[float]) -> None:
    """Numeric fields of a protobuf message in field-number order, nested ones in place."""
    if not hasattr(m, "DESCRIPTOR"):
        if isinstance(m, (list, tuple)) or type(m).__name__.startswith("Repeated"):
            for x in m:
                _proto_leaves(x, out)
        elif _is_number(m):
            out.append(m)
        return
    for name, kind, repeated, time in _proto_fields(m.DESCRIPTOR):
        if time or kind == 2:
            continue
        v = getattr(m, name)
        if kind == 0:
            if repeated:
                out.extend(v)
            else:
                out.append(v)
        elif repeated:
            for x in v:
                _proto_leaves(x, out)
        else:
            _proto_leaves(v, out)


def _child(v: Any, key: str, fields: Callable[[Any], list[str]], get: Callable[..., Any]) -> Any:
    """The field ``key`` of ``v`` (a list index where ``key`` is a number); KeyError names
    the fields there are."""
    if isinstance(v, (list, tuple)) or type(v).__name__.startswith("Repeated"):
        if key.lstrip("-").isdigit() and -len(v) <= int(key) < len(v):
            return v[int(key)]
        raise KeyError(f"index {key} of a list of {len(v)}")
    if isinstance(v, dict):
        if key in v:
            return v[key]
        raise KeyError(f"no field {key!r} (fields: {', '.join(map(str, v)) or 'none'})")
    names = fields(v)
    if key in names:
        return get(v, key)
    raise KeyError(f"no field {key!r} (fields: {', '.join(names) or 'none'})")


def _proto_field_names(m: Any) -> list[str]:
    return [f.name for f in m.DESCRIPTOR.fields] if hasattr(m, "DESCRIPTOR") else []


def extractor(
    encoding: str, schema_name: str, path: tuple[str, ...]
) -> Callable[[Any], Sequence[float | None]]:
    """The function that flattens one decoded message (of ``encoding``) at ``path``."""
    rule = WELL_KNOWN.get(type_name(schema_name)) if not path else None
    where = rule if rule is not None else path
    if encoding == "json":
        # JSON keeps no definition order: a pose's document order may put orientation first
        # (json.dumps(sort_keys=True) does), and [0:3] would take a quaternion as a position.
        pose = rule is not None and type_name(schema_name) in POSE_TYPES

        def json_row(msg: Any) -> list[float | None]:
            v = msg
            for key in where:
                v = _child(v, key, lambda d: [], lambda d, k: d[k])
            out: list[float | None] = []
            _json_leaves(_json_pose(v) if pose else v, out)
            return out

        return json_row
    if encoding == "protobuf":

        def proto_row(msg: Any) -> list[float]:
            v = msg
            for key in where:
                v = _child(v, key, _proto_field_names, getattr)
            out: list[float] = []
            _proto_leaves(v, out)
            return out

        return proto_row

    def ros_row(msg: Any) -> list[float]:
        out: list[float] = []
        v = _ros_get(msg, where)
        if isinstance(v, bytes | bytearray):
            # A uint8[] field (std_msgs/UInt8MultiArray's data) that a rule or a field path
            # chose: its numbers. Unchosen, such bytes (an image) are no signal.
            out.extend(v)
        else:
            _ros_leaves(v, out, top=True)
        return out

    return ros_row


# -- files ---------------------------------------------------------------------------------


def _without_summary(handle: Any) -> Any:
    """A seeking MCAP reader of ``handle`` that ignores the file's summary section (it then
    reads the messages in one pass, as for a file that has none)."""
    from mcap.reader import SeekingReader

    class WithoutSummary(SeekingReader):
        def get_summary(self) -> None:
            return None

    return WithoutSummary(handle, validate_crcs=True)


@dataclass
class Topic:
    """One channel of a file: its encoding, schema and message count (None: not indexed)."""

    name: str
    channel_id: int
    encoding: str
    schema_name: str
    schema_encoding: str
    messages: int | None
    mixed: str | None = None
    """Where the topic's channels decode differently: what they hold (it cannot be read)."""


@dataclass
class Series:
    """One key read from a file: message log times and the flattened rows."""

    topic: str
    times: Array
    rows: Array


@dataclass
class McapFile:
    """An open MCAP file: its reader and topics."""

    path: Path
    handle: Any
    reader: Any
    topics: dict[str, Topic] = field(default_factory=dict)


READ_ERRORS: tuple[type[BaseException], ...] = (
    OSError,
    ValueError,
    EOFError,
    IndexError,
    KeyError,
    RuntimeError,
    struct.error,
)


def _read_errors() -> tuple[type[BaseException], ...]:
    """What a damaged or truncated file can raise while it is read."""
    from mcap.exceptions import McapError
    from mcap.stream_reader import CRCValidationError

    extra: list[type[BaseException]] = [McapError, CRCValidationError]
    try:
        import zstandard

        extra.append(zstandard.ZstdError)
    except ImportError:  # pragma: no cover - mcap depends on zstandard
        pass
    return (*READ_ERRORS, *extra)


class McapSource(FilePerEpisode):
    """One MCAP file, or a folder of them (one episode per file)."""

    format = "mcap"
    default_actions = ()
    default_eef = ()
    default_gripper = ()

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(path)
        try:
            import mcap  # noqa: F401
        except ImportError:
            raise SourceError(
                f"reading MCAP needs the mcap packages: {install_hint('mcap')}", file=self.path
            ) from None
        root = Path(self.path)
        if root.is_dir():
            self._files = mcap_files(root)
            if not self._files:
                raise SourceError("no *.mcap files in the folder", file=self.path)
        else:
            self._files = [root]
        self._names = [p.stem for p in self._files]
        self._open: McapFile | None = None
        self._open_index = -1
        self._topics: dict[int, dict[str, Topic]] = {}
        self._series: dict[tuple[int, str], Series] = {}
        self._clock: dict[int, str] = {}
        self._times: tuple[int, str, Array] | None = None
        """The log times of the last episode read, by episode and clock topic, kept for
        :meth:`frame_times` (skip-view asks for them after reading the episode)."""
        self._errors = _read_errors()
        self._decoders: dict[tuple[str, str, bytes], Callable[[bytes], Any]] = {}

    @classmethod
    def sniff(cls, path: Path) -> bool:
        if path.is_dir():
            return any(p.is_file() for p in path.glob("*.mcap"))
        return path.suffix == ".mcap" or is_mcap_file(path)

    # -- opening -------------------------------------------------------------------------

    def _file(self, episode: int) -> McapFile:
        if self._open is not None and self._open_index == episode:
            return self._open
        self._close_file()
        from mcap.reader import make_reader

        path = self._files[episode]
        try:
            handle = path.open("rb")
        except OSError as e:
            raise self.error(f"cannot open: {e.strerror or e}", episode=episode) from None
        problem = _magic_problem(handle)
        if problem is not None:
            handle.close()
            raise self.error(problem, episode=episode)
        try:
            # CRCs checked: a byte flipped in an uncompressed chunk was read as data.
            reader = make_reader(handle, validate_crcs=True)
            summary = reader.get_summary()
            if summary is not None and not summary.channels and summary.chunk_indexes:
                # A writer that does not repeat its channels in the summary (valid MCAP):
                # the seeking reader looks them up there and fails, so the file is read as
                # one without a summary, in one pass.
                reader = _without_summary(handle)
                summary = None
            topics = self._topics_of(reader, summary)
        except self._errors as e:
            handle.close()
            raise self.error(
                f"cannot read as MCAP (truncated or damaged?): {first_line(e) or type(e).__name__}",
                episode=episode,
            ) from None
        self._open = McapFile(path=path, handle=handle, reader=reader, topics=topics)
        self._open_index = episode
        self._topics[episode] = topics
        return self._open

    @staticmethod
    def _topics_of(reader: Any, summary: Any) -> dict[str, Topic]:
        if summary is None:
            # No summary section (a recorder that never finished it): one pass finds channels.
            seen: dict[str, Topic] = {}
            counts: dict[str, int] = {}
            for schema, channel, _ in reader.iter_messages(log_time_order=False):
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                _add_channel(seen, _topic(channel, schema, None))
            for name, topic in seen.items():
                topic.messages = counts[name]
            return seen
        stats = summary.statistics
        counts_by_id = dict(stats.channel_message_counts) if stats is not None else {}
        if not counts_by_id:
            stats = None  # "an empty map indicates this statistic is not available"
        out: dict[str, Topic] = {}
        for cid, channel in sorted(summary.channels.items()):
            schema = summary.schemas.get(channel.schema_id) if channel.schema_id else None
            _add_channel(out, _topic(channel, schema, counts_by_id.get(cid, 0 if stats else None)))
        return out

    def topics(self, episode: int) -> dict[str, Topic]:
        """The episode file's topics by name."""
        if episode not in self._topics:
            self._file(episode)
        return self._topics[episode]

    def keys(self, episode: int) -> list[str]:
        return sorted(self.topics(episode))

    def _split(self, episode: int, key: str) -> tuple[str, tuple[str, ...]] | None:
        try:
            return split_topic(key, self.topics(episode))
        except ParameterError as e:
            raise self.error(str(e), episode=episode, key=key) from None

    def has(self, episode: int, key: str) -> bool:
        return self._split(episode, key) is not None

    def action_topic(self, episode: int) -> str:
        """The default action topic: the one whose name ends in ``action`` or ``actions``."""
        topics = self.keys(episode)
        found = [t for t in topics if t.endswith(ACTION_SUFFIXES)]
        if len(found) > 1:
            exact = [t for t in found if t.rsplit("/", 1)[-1] in ACTION_SUFFIXES]
            found = exact if exact else found
        if not found:
            raise self.error(
                "no action topic (no topic's name ends in 'action' or 'actions'); its topics: "
                f"{', '.join(topics) or 'none'}; choose one with --actions",
                episode=episode,
                key="actions",
            )
        if len(found) > 1:
            raise self.error(
                f"several action topics ({', '.join(found)}); choose one with --actions",
                episode=episode,
                key="actions",
            )
        return found[0]

    def default_keys(self, episode: int, what: str) -> tuple[str, ...]:
        if what == "actions":
            return (self.action_topic(episode),)
        return ()

    # -- reading -------------------------------------------------------------------------

    def read(self, episode: int, selection: KeySelection | None = None) -> EpisodeSignals:
        sel = selection or KeySelection()
        actions = sel.actions.path if sel.actions is not None else self.action_topic(episode)
        others = [
            s.path
            for s, wanted in ((sel.eef, sel.read_eef), (sel.gripper, sel.read_gripper))
            if s is not None and wanted
        ]
        self._check_folder(episode, actions, others, default=sel.actions is None)
        self._clock[episode] = actions
        self._load(episode, [actions, *others])
        try:
            signals = super().read(episode, sel)
            clock = self._series.get((episode, actions))
            self._times = None if clock is None else (episode, actions, clock.times)
            return signals
        finally:
            self._forget(episode)

    def _forget(self, episode: int) -> None:
        """Drop the series read of ``episode``: an episode is read once, so memory is kept
        to the episode being read."""
        self._series = {k: v for k, v in self._series.items() if k[0] != episode}

    def frame_times(self, episode: int) -> Array | None:
        """The log times of the action messages (the frames), in seconds from the first."""
        clock = self._clock.get(episode) or self.action_topic(episode)
        if self._times is not None and self._times[:2] == (episode, clock):
            ns = self._times[2]  # the episode just read: its messages are not decoded again
        else:
            self._load(episode, [clock])
            try:
                ns = self._series[(episode, clock)].times
            finally:
                self._forget(episode)
        if len(ns) == 0:
            return None
        seconds: Array = (ns - ns[0]).astype(np.float64) / 1e9
        return seconds

    def frames(self, episode: int, selection: KeySelection | None = None) -> int:
        sel = selection.actions if selection is not None else None
        key = sel.path if sel is not None else self.action_topic(episode)
        split = self._split(episode, key)
        if split is not None:
            topic = self.topics(episode)[split[0]]
            if topic.messages and topic.mixed is None:
                return topic.messages
        return self.read(episode, selection).frames

    def _check_folder(self, episode: int, actions: str, others: list[str], default: bool) -> None:
        """In a folder, the episode's file has the first file's action topic and every
        selected topic, with the same schemas (else an error naming this file)."""
        if episode == 0 or len(self._files) < 2:
            return
        first = self._files[0].name
        mine, theirs = self.topics(episode), self.topics(0)
        if default:
            try:
                expected = self.action_topic(0)
            except SourceError:
                expected = None  # the first file's own error comes when it is read
            if expected is not None and expected != actions:
                raise self.error(
                    f"its action topic {actions} differs from {expected} in {first}: the files "
                    "of a folder must have the same topics",
                    episode=episode,
                    key=actions,
                )
        splits = []
        for key in [actions, *others]:
            split = self._split(episode, key)
            split0 = split_topic(key, theirs)
            if split is None and split0 is not None:
                raise self.error(
                    f"lacks topic {split0[0]}, which {first} has: the files of a folder must "
                    f"have the same topics (this file's: {', '.join(sorted(mine)) or 'none'})",
                    episode=episode,
                    key=key,
                )
            if split is not None and split0 is None:
                raise self.error(
                    f"has topic {split[0]}, which {first} lacks: the files of a folder must have "
                    "the same topics",
                    episode=episode,
                    key=key,
                )
            if split is not None and split0 is not None:
                splits.append((key, split[0], split0[0]))
        for key, topic, topic0 in splits:
            a, b = mine[topic], theirs[topic0]
            if (a.schema_name, a.encoding) != (b.schema_name, b.encoding):
                raise self.error(
                    f"topic {topic} holds {a.schema_name} ({a.encoding}), {first} holds "
                    f"{b.schema_name} ({b.encoding}): the files of a folder must have the "
                    "same topics",
                    episode=episode,
                    key=key,
                )

    def _load(self, episode: int, keys: list[str]) -> None:
        """Read every key not yet read, in one pass over the file's messages."""
        todo: dict[str, tuple[str, tuple[str, ...]]] = {}
        for key in keys:
            if (episode, key) in self._series or key in todo:
                continue
            split = self._split(episode, key)
            if split is not None:
                todo[key] = split
        if not todo:
            return
        f = self._file(episode)
        decoders: dict[str, Callable[[bytes], Any]] = {}
        rows: dict[str, list[Sequence[float | None]]] = {k: [] for k in todo}
        times: dict[str, list[int]] = {k: [] for k in todo}
        by_topic: dict[str, list[tuple[str, Callable[[Any], Sequence[float | None]]]]] = {}
        for key, (topic, path) in todo.items():
            info = f.topics[topic]
            if info.mixed is not None:
                raise self.error(
                    "the topic is recorded on channels of different encodings or schemas "
                    f"({info.mixed})",
                    episode=episode,
                    key=topic,
                )
            decoders.setdefault(topic, self._decoder(episode, info, key))
            by_topic.setdefault(topic, []).append(
                (key, extractor(info.encoding, info.schema_name, path))
            )
        count: dict[str, int] = dict.fromkeys(by_topic, 0)
        key = next(iter(todo))
        try:
            for _schema, channel, message in f.reader.iter_messages(
                topics=list(by_topic), log_time_order=True
            ):
                topic = channel.topic
                n = count[topic]
                count[topic] = n + 1
                try:
                    decoded = decoders[topic](message.data)
                except Exception as e:  # any decoder failure is bad input
                    raise self.error(
                        f"cannot decode message {n} of topic {topic} ({f.topics[topic].encoding}):"
                        f" {first_line(e) or type(e).__name__}",
                        episode=episode,
                        key=topic,
                    ) from None
                for key, extract in by_topic[topic]:
                    try:
                        rows[key].append(extract(decoded))
                    except KeyError as e:
                        raise self.error(
                            f"message {n} of topic {topic}: {e.args[0] if e.args else e}",
                            episode=episode,
                            key=key,
                        ) from None
                    times[key].append(message.log_time)
        except SourceError:
            raise
        except self._errors as e:
            raise self.error(
                f"cannot read as MCAP (truncated or damaged?): {first_line(e) or type(e).__name__}",
                episode=episode,
                key=key,
            ) from None
        for topic, n in count.items():
            stated = f.topics[topic].messages
            if stated is not None and stated != n:
                # The frame count (and where --external masks fall) comes from the summary.
                raise self.error(
                    f"the summary section counts {stated} messages of topic {topic}, the "
                    f"file holds {n} (a damaged summary)",
                    episode=episode,
                    key=topic,
                )
        for key, (topic, _) in todo.items():
            self._series[(episode, key)] = Series(
                topic=topic,
                times=np.asarray(times[key], dtype=np.int64),
                rows=self._stack(episode, key, rows[key]),
            )

    def _stack(self, episode: int, key: str, rows: list[Sequence[float | None]]) -> Array:
        if not rows:
            return np.empty((0, 0), dtype=np.float64)
        width = len(rows[0])
        for i, row in enumerate(rows):
            if len(row) != width:
                raise self.error(
                    f"messages flatten to different numbers of values ({width} at message 0, "
                    f"{len(row)} at message {i}); select a fixed-size field",
                    episode=episode,
                    key=key,
                )
        try:
            arr = np.asarray(rows, dtype=np.float64)  # a JSON null (None) becomes NaN
        except (TypeError, ValueError, OverflowError) as e:  # OverflowError: a JSON int > 1e308
            raise self.error(f"cannot read as numbers: {e}", episode=episode, key=key) from None
        # A JSON field null in every message is no number (SPEC section 7): left out. One
        # null where other messages hold a number stays NaN, refused as non-finite: leaving
        # it out would shift that message's later values into other columns.
        void = np.isnan(arr).all(axis=0)
        if void.any():
            void &= np.array([all(row[j] is None for row in rows) for j in range(width)])
            arr = arr[:, ~void]
        if arr.shape[1] == 0:
            raise self.error(
                "the messages hold no numbers (choose a numeric field with a field path)",
                episode=episode,
                key=key,
            )
        return arr

    def _decoder(self, episode: int, info: Topic, key: str) -> Callable[[bytes], Any]:
        from mcap.records import Schema

        enc = info.encoding
        if enc == "json":
            return json.loads
        f = self._file(episode)
        schema: Any = None
        summary = f.reader.get_summary()
        if summary is not None:
            channel = summary.channels.get(info.channel_id)
            schema = summary.schemas.get(channel.schema_id) if channel is not None else None
        if schema is None and info.schema_encoding:
            schema = next(
                (s for s, c, _ in f.reader.iter_messages(topics=[info.name]) if s is not None),
                None,
            )
        if enc == "cdr":
            if info.schema_encoding != "ros2msg" or not isinstance(schema, Schema):
                raise self.error(
                    f"topic {info.name}: CDR messages need a ros2msg schema, this one has "
                    f"{info.schema_encoding or 'none'} (ros2idl is not supported)",
                    episode=episode,
                    key=key,
                )
            try:
                from mcap_ros2.decoder import DecoderFactory as Ros2
            except ImportError:
                raise self.error(
                    f"reading ROS 2 messages needs mcap-ros2-support: {install_hint('mcap')}",
                    episode=episode,
                    key=key,
                ) from None
            factory: Any = Ros2()
        elif enc == "protobuf":
            if info.schema_encoding != "protobuf" or not isinstance(schema, Schema):
                raise self.error(
                    f"topic {info.name}: protobuf messages need a protobuf schema, this one has "
                    f"{info.schema_encoding or 'none'}",
                    episode=episode,
                    key=key,
                )
            try:
                from mcap_protobuf.decoder import DecoderFactory as Proto
            except ImportError:
                raise self.error(
                    "reading protobuf messages needs mcap-protobuf-support and protobuf: "
                    f"{install_hint('mcap')}",
                    episode=episode,
                    key=key,
                ) from None
            factory = Proto()
        else:
            raise self.error(
                f"topic {info.name}: unknown message encoding {enc!r} (readable: "
                f"{', '.join(ENCODINGS)})",
                episode=episode,
                key=key,
            )
        cache_key = (enc, str(schema.name), bytes(schema.data))
        cached = self._decoders.get(cache_key)
        if cached is not None:
            return cached
        try:
            # mcap_ros2's parser prints what it rejects: the one error line says it.
            with (
                contextlib.redirect_stdout(io.StringIO()),
                contextlib.redirect_stderr(io.StringIO()),
            ):
                decoder = factory.decoder_for(enc, schema)
        except Exception as e:  # a schema the decoder rejects is bad input
            raise self.error(
                f"topic {info.name}: cannot parse schema {info.schema_name}: {e}",
                episode=episode,
                key=key,
            ) from None
        if decoder is None:
            raise self.error(
                f"topic {info.name}: no decoder for {enc} with schema {info.schema_name}",
                episode=episode,
                key=key,
            )
        # The files of a folder share their schemas: parse each once.
        self._decoders[cache_key] = decoder
        return decoder  # type: ignore[no-any-return]

    def read_array(self, episode: int, key: str) -> Array | None:
        split = self._split(episode, key)
        if split is None:
            return None
        clock = self._clock.get(episode) or self.action_topic(episode)
        self._load(episode, [clock, key])
        series = self._series[(episode, key)]
        if key == clock:
            return series.rows
        base = self._series[(episode, clock)]
        if series.topic == base.topic:
            return series.rows  # the same messages: no alignment
        return self._align(episode, key, series, base)

    def _align(self, episode: int, key: str, series: Series, base: Series) -> Array:
        """For each action message, the latest message of ``series`` at or before it."""
        if len(base.times) == 0:
            return np.empty((0, series.rows.shape[1] if series.rows.ndim == 2 else 0))
        if len(series.times) == 0:
            raise self.error(
                f"topic {series.topic} has no messages to align to the action messages",
                episode=episode,
                key=key,
            )
        at = np.searchsorted(series.times, base.times, side="right") - 1
        if at[0] < 0:
            raise self.error(
                f"no message of topic {series.topic} at or before the first action message "
                f"(log time {int(base.times[0])} ns; its first is at {int(series.times[0])} ns)",
                episode=episode,
                key=key,
            )
        return series.rows[at]

    def _close_file(self) -> None:
        if self._open is not None:
            self._open.handle.close()
        self._open = None
        self._open_index = -1

    def close(self) -> None:
        self._close_file()
        self._series = {}
        self._times = None


def _magic_problem(handle: Any) -> str | None:
    """Why the file is no complete MCAP file, by its magic at both ends; None when it is."""
    try:
        head = handle.read(len(MCAP_MAGIC))
        size = handle.seek(0, os.SEEK_END)
        handle.seek(max(0, size - len(MCAP_MAGIC)))
        tail = handle.read(len(MCAP_MAGIC))
        handle.seek(0)
    except OSError as e:
        return f"cannot read: {e.strerror or e}"
    if head != MCAP_MAGIC:
        return "not an MCAP file: it does not start with the MCAP magic"
    if size < 2 * len(MCAP_MAGIC) + 1 or tail != MCAP_MAGIC:
        return (
            "truncated MCAP: the file does not end with the MCAP magic (cut off, or a "
            "recording that was never finished)"
        )
    return None


def _add_channel(topics: dict[str, Topic], topic: Topic) -> None:
    """Count ``topic`` (one channel) in ``topics``: a topic's messages are read from all its
    channels, so a second channel of one topic adds its messages, and must decode alike."""
    seen = topics.get(topic.name)
    if seen is None:
        topics[topic.name] = topic
        return
    kind = (topic.encoding, topic.schema_name, topic.schema_encoding)
    if (seen.encoding, seen.schema_name, seen.schema_encoding) != kind and seen.mixed is None:
        # Refused only where the topic is read: a topic nobody selects may mix as it likes.
        first = f"{seen.encoding} {seen.schema_name or '(no schema)'}"
        seen.mixed = f"{first}; {topic.encoding} {topic.schema_name or '(no schema)'}"
    if seen.messages is None or topic.messages is None:
        seen.messages = None
    else:
        seen.messages += topic.messages


def _topic(channel: Any, schema: Any, messages: int | None) -> Topic:
    return Topic(
        name=str(channel.topic),
        channel_id=int(channel.id),
        encoding=str(channel.message_encoding),
        schema_name=str(schema.name) if schema is not None else "",
        schema_encoding=str(schema.encoding) if schema is not None else "",
        messages=messages,
    )
