"""Writing a rosbag2 bag as ``ros2 bag record -s mcap`` does: :class:`BagWriter`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
from dataclasses import dataclass
import os
from pathlib import Path
import struct
from typing import Any

from mcap.exceptions import McapError
from mcap.writer import (CompressionType, IndexType, LIBRARY_IDENTIFIER,
                         Writer as _McapWriter)
# mcap_ros2 has no public encoder: its Writer.write_message calls this, on channels of its own.
from mcap_ros2._dynamic import serialize_dynamic
import numpy as np

from ..errors import BagError
from ..interface import QosSpec
from .definitions import _parse_quietly, message_definition, SCHEMA_ENCODING
from .metadata import (_bag_metadata, _dump_yaml, _reindex_hint, _topic_metadata,
                       _write_metadata_yaml, FileSpan, offered_qos_profiles,
                       ROSBAG2_METADATA_RECORD)

PROFILE = 'ros2'
# ~5,000 msg/s of 100-500 B is 0.6-2.7 MB/s of records: 512 KiB chunks or one second of log
# time, whichever comes first, keep what a SIGKILL can lose under about a second.
DEFAULT_CHUNK_SIZE = 512 * 1024
DEFAULT_CHUNK_DURATION_NS = 1_000_000_000

_LIBRARY = f'tvc_core.bag ({LIBRARY_IDENTIFIER})'

_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE, '': CompressionType.NONE}
# rosbag2_storage_mcap's --storage-preset-profile values ('' = this writer's own defaults)
STORAGE_PRESET_PROFILES = {
    '': {},
    'none': {'compression': 'none'},
    'fastwrite': {'compression': 'none', 'chunked': False, 'crcs': False},
    'zstd_fast': {'compression': 'zstd'},
    'zstd_small': {'compression': 'zstd', 'chunk_size': 4 * 1024 * 1024},
}


@dataclass
class _WriterTopic:
    name: str
    type: str
    serialization_format: str
    profiles: list[dict[str, Any]]
    type_hash: str
    definition: str
    channel_id: int
    count: int = 0
    encoder: Any = None


def _plain(value: Any) -> Any:
    """A message as dicts, lists and Python scalars, the shape serialize_dynamic takes."""
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (bytearray, memoryview)):
        return bytes(value)
    if isinstance(value, (str, bytes, int, float, bool)) or value is None:
        return value
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    slots = [s for cls in type(value).__mro__ for s in getattr(cls, '__slots__', ())]
    fields = dict(vars(value)) if hasattr(value, '__dict__') else {}
    fields.update({s: getattr(value, s) for s in slots if hasattr(value, s)})
    if fields:
        return {k: _plain(v) for k, v in fields.items() if not k.startswith('_')}
    return value


class BagWriter:
    """Writes a rosbag2 (Jazzy, mcap) bag directory.

    Parameters
    ----------
    bag_dir : str or os.PathLike
        The bag directory; it must not hold a bag yet (other files, such as the logs of the
        run, may be there). The MCAP is ``<dirname>_0.mcap`` (then ``_1``, ``_2`` ... when
        split).
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression (``storage_preset_profile`` sets it too).
    chunk_size : int
        A chunk is finished once its records reach this many (uncompressed) bytes.
    chunk_duration_ns : int
        ... or once it spans this much log time. Together they bound what a killed writer loses.
    ros_distro : str
        The ``ros_distro`` written to the metadata.
    custom_data : mapping of str to str, optional
        rosbag2's ``custom_data`` (``ros2 bag record --custom-data``).
    max_bag_size : int
        Start a new file before a message once the current one holds this many bytes (0: never),
        as ``ros2 bag record --max-bag-size``.
    max_bag_duration_ns : int
        ... or once the message is this much log time after the file's first (0: never), as
        ``--max-bag-duration``.
    storage_preset_profile : {'', 'none', 'fastwrite', 'zstd_fast', 'zstd_small'}
        rosbag2 mcap's presets: ``none`` uncompressed chunks, ``fastwrite`` no chunks and no
        CRCs, ``zstd_fast`` zstd chunks with CRCs, ``zstd_small`` the same in 4 MiB chunks
        (mcap's Python writer has one zstd level, so the two differ only in chunk size);
        '' keeps ``compression`` and ``chunk_size``.

    Examples
    --------
    >>> with BagWriter('run1') as bag:                                       # doctest: +SKIP
    ...     bag.add_topic('/chatter', 'std_msgs/msg/String', RELIABLE)
    ...     bag.write_message('/chatter', {'data': 'hi'}, log_time_ns=2, publish_time_ns=1)
    """

    def __init__(self, bag_dir: str | os.PathLike[str], *, compression: str = 'zstd',
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 chunk_duration_ns: int = DEFAULT_CHUNK_DURATION_NS, ros_distro: str = 'jazzy',
                 custom_data: Mapping[str, str] | None = None, max_bag_size: int = 0,
                 max_bag_duration_ns: int = 0, storage_preset_profile: str = '') -> None:
        self._closed = True            # until the file is open, close() has nothing to do
        if storage_preset_profile not in STORAGE_PRESET_PROFILES:
            raise BagError(f'unknown storage preset profile {storage_preset_profile!r}: use '
                           + ', '.join(p for p in STORAGE_PRESET_PROFILES if p))
        preset = STORAGE_PRESET_PROFILES[storage_preset_profile]
        compression = preset.get('compression', compression)
        chunk_size = preset.get('chunk_size', chunk_size)
        self._chunked = preset.get('chunked', True)
        self._crcs = preset.get('crcs', True)
        if compression not in _COMPRESSION:
            raise BagError(f'unknown compression {compression!r}: use zstd, lz4 or none')
        if chunk_size <= 0 or chunk_duration_ns <= 0:
            raise BagError('chunk_size and chunk_duration_ns must be positive')
        if max_bag_size < 0 or max_bag_duration_ns < 0:
            raise BagError('max_bag_size and max_bag_duration_ns must be >= 0 (0: no split)')
        self._dir = Path(bag_dir)
        if self._dir.exists() and (not self._dir.is_dir() or any(
                p.name == 'metadata.yaml' or p.suffix == '.mcap' for p in self._dir.iterdir())):
            raise BagError(f'bag directory {self._dir} already holds a bag; '
                           'choose a new name or delete it')
        try:
            self._dir.mkdir(parents=True, exist_ok=True)
            self._stem = self._dir.resolve().name
        except OSError as exc:
            raise BagError(f'cannot create bag {self._dir}: {exc.strerror or exc}') from None
        self._compression = _COMPRESSION[compression]
        self._ros_distro = ros_distro
        self._custom_data = dict(custom_data or {})
        self._chunk_size = int(chunk_size)
        self._chunk_duration_ns = int(chunk_duration_ns)
        self._max_bag_size = int(max_bag_size)
        self._max_bag_duration_ns = int(max_bag_duration_ns)
        self._topics: dict[str, _WriterTopic] = {}
        self._schema_ids: dict[str, int] = {}
        self._files: list[FileSpan] = []
        self._chunk_bytes = 0
        self._chunk_first_ns: int | None = None
        self._open_file()
        self._closed = False

    def _open_file(self) -> None:
        """Start the next file of the bag, with every topic known so far (a split file is
        complete in itself, as rosbag2 writes it)."""
        span = FileSpan(f'{self._stem}_{len(self._files)}.mcap')
        self._path = self._dir / span.name
        try:
            self._stream = open(self._path, 'wb')
        except OSError as exc:
            raise BagError(f'cannot create bag {self._dir}: {exc.strerror or exc}') from None
        try:
            # The chunk policy is ours (see write()): mcap's own size limit never fires.
            self._mcap = _McapWriter(self._stream, chunk_size=2 ** 62,
                                     compression=self._compression,
                                     index_types=IndexType.ALL, repeat_channels=True,
                                     repeat_schemas=True, use_chunking=self._chunked,
                                     use_statistics=True, use_summary_offsets=True,
                                     enable_crcs=self._crcs)
            self._files.append(span)
            self._mcap.start(profile=PROFILE, library=_LIBRARY)
            self._schema_ids = {}
            for entry in self._topics.values():
                entry.channel_id = self._register(entry.name, entry.type,
                                                  entry.serialization_format, entry.definition,
                                                  entry.profiles, entry.type_hash)
            self._write_metadata_record()     # rosbag2 does so on open, then again on close
            self._stream.flush()
        except (McapError, OSError, ValueError) as exc:
            self._stream.close()
            raise BagError(f'cannot write {self._path}: {exc}') from None
        self._chunk_bytes = 0
        self._chunk_first_ns = None

    def _finish_file(self) -> None:
        try:
            self._write_metadata_record()
            self._mcap.finish()
        finally:
            self._stream.close()

    # -- context manager ---------------------------------------------------------------------

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:      # noqa: BLE001 - never raise from a finalizer
            pass

    # -- properties ----------------------------------------------------------------------------

    @property
    def bag_dir(self) -> Path:
        """The bag directory."""
        return self._dir

    @property
    def path(self) -> Path:
        """The MCAP file being written (the last one of a split bag)."""
        return self._path

    @property
    def paths(self) -> list[Path]:
        """Every MCAP file of the bag so far, in order."""
        return [self._dir / f.name for f in self._files]

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(t.count for t in self._topics.values())

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    # -- writing -------------------------------------------------------------------------------

    def _register(self, name: str, type_name: str, serialization_format: str, text: str,
                  profiles: list[dict[str, Any]], type_hash: str) -> int:
        schema_id = self._schema_ids.get(type_name)
        if schema_id is None:
            schema_id = self._mcap.register_schema(type_name, SCHEMA_ENCODING,
                                                   text.encode('utf-8'))
            self._schema_ids[type_name] = schema_id
        return self._mcap.register_channel(
            name, serialization_format, schema_id,
            {'offered_qos_profiles': _dump_yaml(profiles), 'topic_type_hash': type_hash})

    def add_topic(self, name: str, type_name: str,
                  qos: QosSpec | Sequence[QosSpec] | None = None, *,
                  serialization_format: str = 'cdr',
                  definition: tuple[str, str] | None = None) -> None:
        """Create a topic (a schema for its type if new, and a channel).

        Parameters
        ----------
        name : str
            Fully qualified topic name.
        type_name : str
            ``pkg/msg/Type``.
        qos : QosSpec or sequence of QosSpec, optional
            The offered QoS profiles (one per publisher).
        serialization_format : str
            The channel's message encoding; rosbag2 records ``cdr``.
        definition : tuple of str, optional
            ``(full definition, type hash)``; by default :func:`message_definition`.
        """
        self._check_open()
        if not isinstance(name, str) or not name:
            raise BagError(f'invalid topic name {name!r}')
        if name in self._topics:
            if self._topics[name].type != type_name:
                raise BagError(f'topic {name} already exists with type {self._topics[name].type}'
                               f', not {type_name}')
            return
        text, type_hash = definition if definition is not None else message_definition(type_name)
        profiles = offered_qos_profiles(qos)
        try:
            channel_id = self._register(name, type_name, serialization_format, text, profiles,
                                        type_hash)
        except (McapError, OSError, ValueError) as exc:
            raise BagError(f'cannot add topic {name} to {self._path}: {exc}') from None
        self._topics[name] = _WriterTopic(name, type_name, serialization_format, profiles,
                                          type_hash, text, channel_id)

    def _should_split(self, log_time_ns: int) -> bool:
        """rosbag2's rule (SequentialWriter::should_split_bagfile), checked before a message."""
        span = self._files[-1]
        if not span.count:
            return False
        if self._max_bag_size and self._stream.tell() >= self._max_bag_size:
            return True
        return bool(self._max_bag_duration_ns) and span.start_ns is not None \
            and log_time_ns - span.start_ns >= self._max_bag_duration_ns

    def write(self, topic: str, data: bytes | bytearray | memoryview, *, log_time_ns: int,
              publish_time_ns: int, sequence: int = 0) -> None:
        """Write one already serialized message (what a recorder receives).

        Parameters
        ----------
        topic : str
            A topic made by :meth:`add_topic`.
        data : bytes-like
            The serialized (CDR) message.
        log_time_ns, publish_time_ns : int
            Receive and send time, nanoseconds (rosbag2's ``recv_timestamp``/``send_timestamp``).
        sequence : int
            The MCAP sequence field.
        """
        self._check_open()
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f'unknown topic {topic!r}: call add_topic() before writing to it')
        for label, value in (('log_time_ns', log_time_ns), ('publish_time_ns', publish_time_ns)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
                    or not 0 <= int(value) < 2 ** 63:
                raise BagError(f'{label} must be an integer number of nanoseconds in '
                               f'[0, 2**63), got {value!r}')
        log_time_ns, publish_time_ns = int(log_time_ns), int(publish_time_ns)
        payload = bytes(data)
        try:
            if self._should_split(log_time_ns):
                self._finish_file()
                self._open_file()
            self._mcap.add_message(entry.channel_id, log_time_ns, payload, publish_time_ns,
                                   int(sequence) & 0xFFFFFFFF)
        except (McapError, OSError, struct.error) as exc:
            raise BagError(f'cannot write to {self._path}: {exc}') from None
        entry.count += 1
        self._files[-1].add(log_time_ns)
        self._chunk_bytes += 31 + len(payload)           # the Message record's size
        if self._chunk_first_ns is None:
            self._chunk_first_ns = log_time_ns
        if (self._chunk_bytes >= self._chunk_size
                or abs(log_time_ns - self._chunk_first_ns) >= self._chunk_duration_ns):
            self.flush()

    def write_message(self, topic: str, message: Any, *, log_time_ns: int,
                      publish_time_ns: int, sequence: int = 0) -> None:
        """Serialize a message (dicts/objects, lists or numpy arrays) to CDR and write it.

        Nested messages may be dicts or objects with the field attributes; arrays may be
        lists, tuples or numpy arrays; missing fields take their defaults (zero, empty).
        """
        self._check_open()
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f'unknown topic {topic!r}: call add_topic() before writing to it')
        try:
            if entry.encoder is None:
                encoders = _parse_quietly(serialize_dynamic, entry.type, entry.definition)
                entry.encoder = encoders[entry.type]
            data = entry.encoder(_plain(message))
        except Exception as exc:       # noqa: BLE001 - mcap_ros2 raises many kinds
            raise BagError(f'cannot serialize a message for {topic} as {entry.type}: '
                           f'{type(exc).__name__}: {exc}') from None
        self.write(topic, data, log_time_ns=log_time_ns, publish_time_ns=publish_time_ns,
                   sequence=sequence)

    def flush(self) -> None:
        """End the chunk in progress and hand everything written to the operating system."""
        self._check_open()
        try:
            self._mcap.flush()
        except (McapError, OSError) as exc:
            raise BagError(f'cannot write to {self._path}: {exc}') from None
        self._chunk_bytes = 0
        self._chunk_first_ns = None

    def close(self) -> None:
        """Finish the MCAP (summary, indexes) and write ``metadata.yaml``; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._finish_file()
            _write_metadata_yaml(self._dir, self.metadata())
        except Exception as exc:       # noqa: BLE001 - report any failure as one line
            if isinstance(exc, BagError):
                raise
            raise BagError(f'cannot finish {self._path}: {exc}; {_reindex_hint(self._dir)}') \
                from None

    def update_custom_data(self, key: str, value: str) -> None:
        """Set one entry of ``custom_data`` before the bag is closed (metadata.yaml and the
        closing metadata record carry it; a bag cut short keeps the one written on open)."""
        self._check_open()
        self._custom_data[str(key)] = str(value)

    def metadata(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` mapping of what was written so far."""
        topics = [(_topic_metadata(t.name, t.type, t.serialization_format, t.profiles,
                                   t.type_hash), t.count) for t in self._topics.values()]
        return _bag_metadata(files=self._files, topics=topics, ros_distro=self._ros_distro,
                             custom_data=self._custom_data)

    # -- internals ---------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'bag writer for {self._dir} is closed')

    def _write_metadata_record(self) -> None:
        self._mcap.add_metadata(ROSBAG2_METADATA_RECORD,
                                {'serialized_metadata': _dump_yaml(self.metadata())})
