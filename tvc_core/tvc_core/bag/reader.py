"""Reading a rosbag2 mcap bag without ROS: :class:`BagReader`, :func:`open_bag`.

A bag directory (of one file or split into several) or one ``.mcap`` file, read through mcap's
reader; the MCAP of a recorder that was killed is read up to its damage (its complete chunks).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
import heapq
import io
import itertools
import os
from pathlib import Path
import re
from typing import Any, BinaryIO
import warnings
import zlib

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.reader import FOOTER_SIZE, SeekingReader
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message, Metadata,
                          Schema, Statistics)
from mcap.stream_reader import breakup_chunk, MAGIC_SIZE, StreamReader
from mcap.summary import Summary
from mcap.writer import MCAP0_MAGIC
from mcap_ros2.decoder import DecoderFactory
import yaml

from ..errors import BagError
from .definitions import _parse_quietly, SCHEMA_ENCODING
from .metadata import (_reindex_hint, FileSpan, LOG_TIME_OFFSET_KEY, METADATA_FILE,
                       ROSBAG2_METADATA_RECORD, STORAGE_IDENTIFIER)


class BagWarning(UserWarning):
    """A bag reads, but something is off (truncated file, stale or missing metadata.yaml)."""


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag.

    Attributes
    ----------
    name, type, serialization_format : str
        Topic name, ``pkg/msg/Type`` and the message encoding (``cdr``).
    message_count : int
        Messages of the topic in the MCAP.
    offered_qos_profiles : str
        The channel's QoS YAML string (see :func:`offered_qos_profiles_yaml`).
    type_description_hash : str
        ``RIHS01_...`` (``''`` when the channel has none).
    """

    name: str
    type: str
    serialization_format: str
    message_count: int
    offered_qos_profiles: str
    type_description_hash: str


@dataclass(frozen=True, slots=True)
class BagMessage:
    """One message as stored: topic, type, times (ns) and the serialized data."""

    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


@dataclass(frozen=True, slots=True)
class DecodedBagMessage:
    """One message with its decoded value (attributes named after the fields)."""

    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    message: Any


class _StrictFile:
    """A file whose short read raises EndOfFile: mcap's ReadDataStream fails only on an empty
    read, so a record cut off by truncation would otherwise parse from what is left of it."""

    def __init__(self, stream: BinaryIO) -> None:
        self._stream = stream

    def read(self, length: int) -> bytes:
        data = self._stream.read(length)
        if len(data) != length:
            raise EndOfFile()
        return data


class _KnownSummaryReader(SeekingReader):
    """mcap's SeekingReader with the summary known already: read on opening, or rebuilt from the
    complete chunks of a file that has none."""

    def __init__(self, stream: BinaryIO, summary: Summary) -> None:
        super().__init__(stream, validate_crcs=True)
        self._known_summary = summary

    def get_summary(self) -> Summary:
        return self._known_summary

    def in_log_time_order(self, topics: set[str] | None
                          ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """What ``iter_messages(topics, log_time_order=True)`` yields, in the same order (log
        time, then chunk offset, then place in the chunk), through a heap of plain tuples: mcap's
        queue orders Python objects by method calls, which cost more than reading the chunks
        (docs/ros2.md, Replay, has the figures). A chunk is read once the heap's first message
        is not before the chunk's first."""
        summary = self._known_summary
        if not summary.chunk_indexes:        # a file without chunks: mcap reads it whole
            yield from self.iter_messages(topics, log_time_order=True)
            return
        chunks = sorted(
            (c for c in summary.chunk_indexes if topics is None or not c.message_index_offsets
             or any(summary.channels[i].topic in topics for i in c.message_index_offsets)),
            key=lambda c: (c.message_start_time, c.chunk_start_offset))
        heap: list = []
        push, pop = heapq.heappush, heapq.heappop
        channels, schemas = summary.channels, summary.schemas
        k = 0
        while k < len(chunks) or heap:
            while k < len(chunks) and (not heap or chunks[k].message_start_time <= heap[0][0]):
                offset = chunks[k].chunk_start_offset
                self._stream.seek(offset + 1 + 8, io.SEEK_SET)
                chunk = Chunk.read(ReadDataStream(self._stream))
                for index, record in enumerate(breakup_chunk(chunk,
                                                             validate_crc=self._validate_crcs)):
                    if isinstance(record, Message):
                        channel = channels[record.channel_id]
                        if topics is None or channel.topic in topics:
                            push(heap, (record.log_time, offset, index, channel, record))
                k += 1
            _, _, _, channel, record = pop(heap)
            yield schemas.get(channel.schema_id) if channel.schema_id else None, channel, record


def _record_name(stream: BinaryIO, offset: int) -> str:
    """'Chunk', 'MessageIndex' ... of the record at ``offset``, for a one-line message."""
    stream.seek(offset)
    opcode = stream.read(1)
    try:
        return Opcode(opcode[0]).name.title().replace('_', '')
    except (IndexError, ValueError):
        return f'unknown (opcode 0x{opcode.hex()})'


class _McapFile:
    """One MCAP as the reader knows it: header, summary, Metadata records, damage found.

    The summary of an intact file is mcap's. A file without one -- a writer killed before it
    finished, or one that wrote none -- is scanned with mcap's StreamReader up to the first
    damage, and the summary (chunk indexes, statistics) is rebuilt from its complete chunks, for
    mcap's reader to read them by.
    """

    def __init__(self, path: Path, hint: str) -> None:
        self.path = path
        self.hint = hint
        self.header: Header | None = None
        self.summary = Summary()
        self.metadata_records: list[Metadata] = []
        self.loose: list[Message] = []      # messages outside chunks (a scanned file's)
        self._counts: dict[int, int] = {}    # messages per channel (a scanned file's)
        self.scanned = False
        self.truncated = False
        self.damage = ''
        try:
            size = path.stat().st_size
            if size == 0:
                raise BagError(f'{path} is empty (0 bytes): nothing was recorded; delete the bag')
            with open(path, 'rb') as stream:
                if stream.read(MAGIC_SIZE) != MCAP0_MAGIC:
                    raise BagError(f'{path} is not an MCAP file (bad magic bytes)')
                if not self._read_summary(stream, size):
                    self._scan(stream, size)
        except OSError as exc:
            raise BagError(f'cannot read {path}: {exc.strerror or exc}') from None

    def _damaged(self, reason: str) -> None:
        self.truncated = True
        self.damage = reason

    def _read_summary(self, stream: BinaryIO, size: int) -> bool:
        """Read the summary through mcap; False when there is none to use (then scan)."""
        footer = None
        if size >= 2 * MAGIC_SIZE + FOOTER_SIZE:
            try:
                stream.seek(size - MAGIC_SIZE - FOOTER_SIZE)
                footer = next(StreamReader(_StrictFile(stream), skip_magic=True,
                                           record_size_limit=FOOTER_SIZE).records)
            except Exception:      # noqa: BLE001 - whatever is at the end, it is no footer
                pass
        if not isinstance(footer, Footer) or stream.read(MAGIC_SIZE) != MCAP0_MAGIC \
                or not footer.summary_start < size - MAGIC_SIZE - FOOTER_SIZE:
            self._damaged('it has no valid footer (the writer was killed or the disk filled)')
            return False
        if footer.summary_start == 0:
            return False                        # written without a summary: not damage
        # mcap's reader does not check the summary CRC (over the summary and the footer up to
        # the CRC itself); a summary with wrong counts must not be believed
        stream.seek(footer.summary_start)
        covered = stream.read(size - MAGIC_SIZE - 4 - footer.summary_start)
        if footer.summary_crc and zlib.crc32(covered) != footer.summary_crc:
            self._damaged('its summary section is corrupt (CRC mismatch)')
            return False
        try:
            stream.seek(0)
            reader = SeekingReader(stream, record_size_limit=size)
            summary = reader.get_summary()
            header = reader.get_header()
            metadata_records = list(reader.iter_metadata())
        except Exception:             # noqa: BLE001 - any damage: the scan reads what it can
            self._damaged('its summary section cannot be parsed')
            return False
        if summary is None or summary.statistics is None:
            return False                        # the counts are unknown: scan
        self.summary, self.header, self.metadata_records = summary, header, metadata_records
        return True

    def _scan(self, stream: BinaryIO, size: int) -> None:
        """Rebuild the summary from the data section, record by record, up to the first damage."""
        self.scanned = True
        offset = MAGIC_SIZE
        stream.seek(offset)
        try:
            for record in StreamReader(_StrictFile(stream), skip_magic=True, emit_chunks=True,
                                       record_size_limit=size).records:
                if isinstance(record, Chunk):
                    self._add_chunk(record, offset, stream.tell() - offset)
                elif isinstance(record, Header):
                    self.header = record
                elif isinstance(record, Schema):
                    self.summary.schemas[record.id] = record
                elif isinstance(record, Channel):
                    self.summary.channels[record.id] = record
                elif isinstance(record, Message):
                    self._add_messages([record])
                    self.loose.append(record)
                elif isinstance(record, Metadata):
                    self.metadata_records.append(record)
                elif isinstance(record, (DataEnd, Footer)):
                    break
                offset = stream.tell()
        except (EndOfFile, RecordLengthLimitExceeded):
            if offset < size:
                self._damaged(f'it is cut off inside the {_record_name(stream, offset)} record '
                              f'at byte {offset}')
            elif not self.truncated:
                self._damaged(f'it ends at byte {offset} without a footer')
        except Exception as exc:         # noqa: BLE001 - damage of any kind ends the scan
            self._damaged(f'its {_record_name(stream, offset)} record at byte {offset} is '
                          f'corrupt ({type(exc).__name__}: {exc})')
        if self.header is None and not self.summary.chunk_indexes and not self.loose:
            raise BagError(f'{self.path} is not a readable MCAP file: {self.damage}')
        chunks = self.summary.chunk_indexes
        self.summary.statistics = Statistics(
            message_count=sum(self._counts.values()), schema_count=len(self.summary.schemas),
            channel_count=len(self.summary.channels), attachment_count=0,
            metadata_count=len(self.metadata_records), chunk_count=len(chunks),
            message_start_time=min([c.message_start_time for c in chunks]
                                   + [m.log_time for m in self.loose], default=0),
            message_end_time=max([c.message_end_time for c in chunks]
                                 + [m.log_time for m in self.loose], default=0),
            channel_message_counts=self._counts)

    def _add_chunk(self, chunk: Chunk, offset: int, length: int) -> None:
        """Index a complete chunk (its CRC checked) in the rebuilt summary."""
        records = breakup_chunk(chunk, validate_crc=True)
        for record in records:
            if isinstance(record, Schema):
                self.summary.schemas[record.id] = record
            elif isinstance(record, Channel):
                self.summary.channels[record.id] = record
        messages = [r for r in records if isinstance(r, Message)]
        if not messages:
            return
        self._add_messages(messages)
        times = [m.log_time for m in messages]
        self.summary.chunk_indexes.append(ChunkIndex(
            message_start_time=min(times), message_end_time=max(times),
            chunk_start_offset=offset, chunk_length=length,
            # which channels the chunk holds: all that mcap's reader looks at to skip a chunk
            message_index_offsets=dict.fromkeys({m.channel_id for m in messages}, 0),
            message_index_length=0, compression=chunk.compression,
            compressed_size=len(chunk.data), uncompressed_size=chunk.uncompressed_size))

    def _add_messages(self, messages: list[Message]) -> None:
        """Count messages of known channels (a message of another one is damage)."""
        for message in messages:
            if message.channel_id not in self.summary.channels:
                raise ValueError(f'message on unknown channel {message.channel_id}')
            self._counts[message.channel_id] = self._counts.get(message.channel_id, 0) + 1

    def messages(self, topics: Iterable[str] | None, *, log_time_order: bool = True
                 ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """The messages of ``topics`` (all when None) through mcap's reader, in log-time order
        (ties in file order) or in file order."""
        wanted = None if topics is None else set(topics)
        loose = []
        for message in self.loose:
            channel = self.summary.channels[message.channel_id]
            if wanted is None or channel.topic in wanted:
                loose.append((self.summary.schemas.get(channel.schema_id), channel, message))
        with open(self.path, 'rb') as stream:
            chunked: Iterator[tuple[Schema | None, Channel, Message]] = iter(())
            if self.summary.chunk_indexes or not self.scanned:
                known = _KnownSummaryReader(stream, self.summary)
                chunked = known.in_log_time_order(wanted) if log_time_order else \
                    known.iter_messages(wanted, log_time_order=False)
            if log_time_order:
                loose.sort(key=lambda item: item[2].log_time)
                merged = heapq.merge(chunked, loose, key=lambda item: item[2].log_time)
            else:
                merged = itertools.chain(chunked, loose)
            try:
                yield from merged
            except Exception as exc:         # noqa: BLE001 - a damaged chunk, whatever the kind
                raise BagError(f'{self.path}: a chunk is corrupt ({type(exc).__name__}: {exc}); '
                               f'{self.hint}') from None


_SPLIT_INDEX = re.compile(r'_(\d+)\.mcap$')


def _split_order(path: Path) -> tuple[int, str]:
    """Files of a split bag in rosbag2's order: by the ``_<n>`` before ``.mcap``."""
    match = _SPLIT_INDEX.search(path.name)
    return (int(match.group(1)) if match else -1, path.name)


def _resolve_paths(bag_dir_or_mcap_path: str | os.PathLike[str]
                   ) -> tuple[list[Path], Path | None]:
    """(the MCAP files, in order, the bag directory or None when given a lone .mcap file).

    A bag directory's files are those metadata.yaml lists (``relative_file_paths``), or,
    without a usable metadata.yaml, every ``*.mcap`` in it, in the order of their ``_<n>``.
    """
    path = Path(bag_dir_or_mcap_path)
    if path.is_file() and path.name == METADATA_FILE:     # the bag's metadata.yaml: its bag
        path = path.parent
    if path.is_file():
        return [path], path.parent if (path.parent / METADATA_FILE).exists() else None
    if not path.is_dir():
        raise BagError(f'{path} does not exist')
    listed: list[str] = []
    try:
        info = yaml.safe_load((path / METADATA_FILE).read_text(encoding='utf-8'))
        listed = list(info['rosbag2_bagfile_information']['relative_file_paths'])
    except Exception:          # noqa: BLE001 - missing or bad metadata: look at the files
        pass
    existing = [path / Path(p).name for p in listed if (path / Path(p).name).is_file()]
    found = sorted((p for p in path.glob('*.mcap') if p.is_file()), key=_split_order)
    if existing and set(existing) >= set(found):
        return existing, path
    if not found:
        raise BagError(f'no .mcap file in {path}: not an mcap bag directory')
    return found, path


class BagReader:
    """Reads a rosbag2 mcap bag: a bag directory (of one file or split into several) or one
    ``.mcap`` file.

    Parameters
    ----------
    bag_dir_or_mcap_path : str or os.PathLike
        The bag directory (with or without ``metadata.yaml``) or an ``.mcap`` file.
    strict : bool
        Raise :class:`BagError` on the problems that are otherwise only warned about
        (truncated MCAP, disagreeing or unreadable ``metadata.yaml``).

    Raises
    ------
    BagError
        The file is empty, not MCAP, missing, or damaged beyond reading.
    """

    def __init__(self, bag_dir_or_mcap_path: str | os.PathLike[str], *,
                 strict: bool = False) -> None:
        self._paths, self._dir = _resolve_paths(bag_dir_or_mcap_path)
        self._path = self._paths[0]
        self._hint = _reindex_hint(self._dir if self._dir is not None else self._path.parent)
        self._files = [_McapFile(p, self._hint) for p in self._paths]
        self._mcap = self._files[0]
        self._factory: DecoderFactory | None = None
        self._problems: list[str] = []
        for f in self._files:
            if f.truncated:
                self._problems.append(
                    f'{f.path.name} is truncated: {f.damage}; read '
                    f'{sum(f.summary.statistics.channel_message_counts.values())} messages '
                    f'from {len(f.summary.chunk_indexes)} complete chunks; {self._hint} to '
                    'repair it')
        self._metadata = self._load_metadata()
        schemas = {}
        for f in self._files:
            for schema in f.summary.schemas.values():
                schemas.setdefault((schema.name, schema.encoding), schema)
        for schema in schemas.values():
            if schema.encoding != SCHEMA_ENCODING:
                self._problems.append(f'schema {schema.name} has encoding {schema.encoding!r}, '
                                      f'not {SCHEMA_ENCODING}: its messages cannot be decoded')
        if strict and self._problems:
            raise BagError(self._problems[0])
        for problem in self._problems:
            warnings.warn(problem, BagWarning, stacklevel=2)

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        pass

    # -- properties ----------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The MCAP file (the first one of a split bag)."""
        return self._path

    @property
    def paths(self) -> list[Path]:
        """Every MCAP file of the bag, in order (one unless the bag was split)."""
        return list(self._paths)

    @property
    def bag_dir(self) -> Path | None:
        """The bag directory (None for a lone .mcap file)."""
        return self._dir

    @property
    def metadata(self) -> dict[str, Any] | None:
        """``rosbag2_bagfile_information`` of ``metadata.yaml`` (None when missing/unreadable).

        As parsed, except that ``custom_data: ~`` becomes ``{}``.
        """
        return self._metadata

    @property
    def truncated(self) -> bool:
        """True when an MCAP has no valid summary/footer (the writer was killed)."""
        return any(f.truncated for f in self._files)

    @property
    def problems(self) -> list[str]:
        """One line per problem found on opening (also issued as :class:`BagWarning`)."""
        return list(self._problems)

    @property
    def profile(self) -> str:
        """The profile of the MCAP header: ``ros2`` for rosbag2."""
        return self._mcap.header.profile if self._mcap.header is not None else ''

    @property
    def topics(self) -> list[TopicInfo]:
        """All topics, one per channel (the channels of a topic's type in every file count as
        one), in channel order of their first file."""
        found: dict[tuple[str, str, str], list] = {}
        for f in self._files:
            counts = f.summary.statistics.channel_message_counts
            for cid, channel in sorted(f.summary.channels.items()):
                schema = f.summary.schemas.get(channel.schema_id)
                key = (channel.topic, schema.name if schema is not None else '',
                       channel.message_encoding)
                if key not in found:
                    found[key] = [channel, 0]
                found[key][1] += counts.get(cid, 0)
        return [TopicInfo(
            name=channel.topic, type=type_name, serialization_format=encoding,
            message_count=count,
            offered_qos_profiles=channel.metadata.get('offered_qos_profiles', ''),
            type_description_hash=channel.metadata.get('topic_type_hash', ''))
            for (_, type_name, encoding), (channel, count) in found.items()]

    @property
    def message_count(self) -> int:
        """Messages in the MCAP files (the readable ones when truncated)."""
        return sum(sum(f.summary.statistics.channel_message_counts.values())
                   for f in self._files)

    def _file_counts(self, f: _McapFile) -> int:
        return sum(f.summary.statistics.channel_message_counts.values())

    @property
    def start_time_ns(self) -> int | None:
        """Earliest log time, or None for a bag without messages."""
        return min((f.summary.statistics.message_start_time for f in self._files
                    if self._file_counts(f)), default=None)

    @property
    def end_time_ns(self) -> int | None:
        """Latest log time, or None for a bag without messages."""
        return max((f.summary.statistics.message_end_time for f in self._files
                    if self._file_counts(f)), default=None)

    @property
    def file_spans(self) -> list[FileSpan]:
        """Each file's name, message count and log-time span."""
        out = []
        for f in self._files:
            n = self._file_counts(f)
            stats = f.summary.statistics
            out.append(FileSpan(f.path.name, n, stats.message_start_time if n else None,
                                stats.message_end_time if n else None))
        return out

    @property
    def mcap_metadata(self) -> dict[str, dict[str, str]]:
        """The MCAP Metadata records by name (the last of each name, of the last file that
        has one)."""
        return {r.name: dict(r.metadata) for f in self._files for r in f.metadata_records}

    @property
    def recorded_metadata(self) -> dict[str, Any]:
        """The bag metadata the writer stored inside the MCAP (its ``rosbag2`` record), as a
        mapping without the ``rosbag2_bagfile_information`` key; {} when absent or unreadable.
        It survives a killed writer, whose metadata.yaml never came."""
        serialized = self.mcap_metadata.get(ROSBAG2_METADATA_RECORD, {}).get(
            'serialized_metadata')
        if not serialized:
            return {}
        try:
            loaded = yaml.safe_load(serialized)
        except yaml.YAMLError:
            return {}
        if isinstance(loaded, dict):
            loaded = loaded.get('rosbag2_bagfile_information', loaded)
        return loaded if isinstance(loaded, dict) else {}

    @property
    def custom_data(self) -> dict[str, str]:
        """custom_data of metadata.yaml, or of the MCAP's rosbag2 record when the file is
        gone."""
        meta = self.metadata
        if isinstance(meta, dict) and isinstance(meta.get('custom_data'), dict) \
                and meta['custom_data']:
            return dict(meta['custom_data'])
        custom = self.recorded_metadata.get('custom_data')
        return dict(custom) if isinstance(custom, dict) else {}

    # -- messages ----------------------------------------------------------------------------

    def messages(self, topics: str | Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Stored messages of ``topics`` (all when None), in log-time order."""
        for schema, channel, message in self._iter(topics):
            yield BagMessage(channel.topic, schema.name if schema is not None else '',
                             message.log_time, message.publish_time, message.data)

    def decoded(self, topics: str | Iterable[str] | None = None) -> Iterator[DecodedBagMessage]:
        """Messages of ``topics`` decoded with mcap_ros2 (fields as attributes), log-time order.

        Raises
        ------
        BagError
            When a topic's schema is not ``ros2msg``/``cdr`` or cannot be parsed, or a message
            does not decode with it.
        """
        decoders: dict[tuple[str, str], Any] = {}
        for schema, channel, message in self._iter(topics):
            key = (channel.topic, schema.name if schema is not None else '')
            decoder = decoders.get(key)
            if decoder is None:
                decoder = decoders[key] = self._decoder(channel, schema)
            try:
                value = decoder(message.data)
            except Exception as exc:     # noqa: BLE001
                raise BagError(f'cannot decode the message at log time {message.log_time} on '
                               f'{channel.topic} as {schema.name}: {type(exc).__name__}: {exc}'
                               ) from None
            yield DecodedBagMessage(channel.topic, schema.name, message.log_time,
                                    message.publish_time, message.data, value)

    def schema_problem(self, topic: str) -> str | None:
        """Why the messages of ``topic`` cannot be decoded with the bag's schema, in one line.

        None when they can (or when the bag has no such topic). Only the schema is looked at:
        an encoding other than ``ros2msg``/``cdr``, a missing schema, or a definition the
        ``ros2msg`` parser rejects.
        """
        for f in self._files:
            for channel in f.summary.channels.values():
                if channel.topic == topic:
                    try:
                        self._decoder(channel, f.summary.schemas.get(channel.schema_id))
                    except BagError as exc:
                        return str(exc)
        return None

    # -- internals ---------------------------------------------------------------------------

    def _iter(self, topics: str | Iterable[str] | None
              ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        topics = [topics] if isinstance(topics, str) else topics
        if len(self._files) == 1:
            return self._mcap.messages(topics)
        return heapq.merge(*(f.messages(topics) for f in self._files),
                           key=lambda item: item[2].log_time)

    def _in_file_order(self, topics: Iterable[str] | None
                       ) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """The messages of ``topics`` file by file, each file in its own order (cheaper than
        log-time order when the caller sorts anyway)."""
        topics = None if topics is None else list(topics)
        for f in self._files:
            yield from f.messages(topics, log_time_order=False)

    def _decoder(self, channel: Channel, schema: Schema | None) -> Any:
        if schema is None:
            raise BagError(f'topic {channel.topic} has no schema: its messages cannot be decoded')
        if schema.encoding != SCHEMA_ENCODING or channel.message_encoding != 'cdr':
            raise BagError(f'topic {channel.topic}: schema encoding {schema.encoding!r} / message '
                           f'encoding {channel.message_encoding!r} cannot be decoded (only '
                           f'{SCHEMA_ENCODING} with cdr)')
        if self._factory is None:
            self._factory = DecoderFactory()      # caches the decoder of each schema
        try:
            decoder = _parse_quietly(self._factory.decoder_for, channel.message_encoding, schema)
        except Exception as exc:         # noqa: BLE001 - the rosidl parser raises many kinds
            raise BagError(f'cannot parse the {SCHEMA_ENCODING} schema of {schema.name} on '
                           f'{channel.topic}: {type(exc).__name__}: {exc}') from None
        if decoder is None:
            raise BagError(f'no decoder for {schema.name} on {channel.topic}')
        return decoder

    def _load_metadata(self) -> dict[str, Any] | None:
        if self._dir is None:
            return None
        path = self._dir / METADATA_FILE
        if not path.exists():
            if not self.truncated:
                self._problems.append(f'{self._dir} has no {METADATA_FILE}: read from the MCAP '
                                      f'alone (ros2 bag info/play need the file); {self._hint} '
                                      'to write it')
            return None
        try:
            info = yaml.safe_load(path.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
            if not isinstance(info, dict):
                raise TypeError('not a mapping')
        except Exception as exc:        # noqa: BLE001
            self._problems.append(f'{path} is unreadable ({type(exc).__name__}); {self._hint} '
                                  'to rebuild it')
            return None
        if info.get('custom_data') is None:         # yaml-cpp writes an empty map as ~
            info['custom_data'] = {}
        self._check_metadata(info)
        return info

    def _check_metadata(self, info: dict[str, Any]) -> None:
        try:
            declared = int(info.get('message_count', -1))
            by_topic = {t['topic_metadata']['name']: int(t['message_count'])
                        for t in info.get('topics_with_message_count') or []}
        except (TypeError, KeyError, ValueError):
            self._problems.append(f'{METADATA_FILE} is malformed; {self._hint} to rebuild it')
            return
        if info.get('storage_identifier') != STORAGE_IDENTIFIER:
            self._problems.append(f'{METADATA_FILE} has storage_identifier '
                                  f'{info.get("storage_identifier")!r}, not mcap')
        held = self._path.name if len(self._paths) == 1 else \
            f'its {len(self._paths)} MCAP files'
        if declared != self.message_count:
            self._problems.append(f'{METADATA_FILE} says {declared} messages but '
                                  f'{held} holds {self.message_count}; {self._hint}')
            return
        actual: dict[str, int] = {}
        for topic in self.topics:
            actual[topic.name] = actual.get(topic.name, 0) + topic.message_count
        if by_topic != actual:
            diff = sorted(set(by_topic.items()) ^ set(actual.items()))
            self._problems.append(f'{METADATA_FILE} per-topic counts disagree with '
                                  f'{held} ({diff[0][0]}); {self._hint}')


def log_time_offset_ns(reader: BagReader) -> int:
    """The bag's :data:`LOG_TIME_OFFSET_KEY` (0 when it has none: log times are on the clock
    of the stamps, as in a realtime recording or any rosbag2 bag)."""
    try:
        return max(0, int(reader.custom_data.get(LOG_TIME_OFFSET_KEY, 0) or 0))
    except (TypeError, ValueError):
        return 0


def open_bag(path: str | os.PathLike[str], *, nothing_to: str = 'read'
             ) -> tuple[BagReader, list[str]]:
    """A reader of ``path`` and the warnings opening it gave, as lines (for one-line output).

    A bag cut short before its first complete chunk holds nothing readable: BagError, ending
    "nothing to ``nothing_to``" (what the caller came to do: 'report', 'replay' ...).
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        reader = BagReader(path)
    if reader.truncated and reader.message_count == 0:
        raise BagError(f'{reader.path} was cut short before its first complete chunk: no '
                       f'message can be read; nothing to {nothing_to}')
    return reader, [str(w.message) for w in caught]
