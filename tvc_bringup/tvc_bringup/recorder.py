"""tvc_recorder: records topics as serialized messages into a rosbag2 (Jazzy, mcap) bag.

What ``ros2 bag record -s mcap`` does, for machines without rosbag2: it discovers topics
(all of them, or those listed in ``topics`` or found by ``regex``, less ``exclude``),
subscribes to each with a QoS compatible with every publisher (reliable only if all
publishers are, transient-local likewise, a deep history so a burst is not lost), and writes
each message's CDR bytes with its receive time as log time and the publisher's source
timestamp as publish time. The offered QoS profiles and type hashes go into the bag. The bag is
split into ``<dir>_1.mcap`` ... past ``max_bag_size`` bytes or ``max_bag_duration`` seconds,
and ``storage_preset_profile`` takes rosbag2 mcap's presets.

The receive time (``log_time``): ``'receive'`` is the time DDS received the message (the wall
clock; with ``use_sim_time``, the node clock when the message was taken); ``'clock'`` is the
simulation time of the newest /clock message received before it, read from the /clock the
recorder subscribes to anyway -- what ``use_sim_time`` gives, without rclpy's own /clock
subscription and its Python callback at every simulation step. On simulation time the log
times are the simulation time plus the wall-clock time at start (``log_time_offset_ns``, kept
in custom_data), so the bag is dated; the stamps keep simulation time.

Drops are counted from gaps in each publisher's sequence numbers. Chunks are flushed at least
every ``flush_period_s``, so a recorder killed with SIGKILL loses at most that much; SIGINT and
SIGTERM close the bag properly (summary, metadata.yaml). A write that fails (a full disk, an I/O
error) stops the recording with one ERROR line: what was written before stays readable (every
complete chunk; ``tvc bag reindex`` repairs the rest) and the node exits with status 1.
"""

from __future__ import annotations

import json
import re
import signal
import time

from tvc_core.bag import BagError, BagWriter, LOG_TIME_OFFSET_KEY
from tvc_core.cdr import CdrError, decode_clock
from tvc_core.interface import CLOCK_TOPIC
from tvc_core.recorded_run import CUSTOM_KEY
from tvc_ros.node import TvcNode
from tvc_ros.params import declare, install_epoch_hook
from tvc_ros.discovery import new_topics
from tvc_ros.polling import Poller
from tvc_ros.qos import accepting_all
from tvc_ros.runner import main_for

__all__ = ['RecorderNode', 'main', 'selection_text']


def selection_text(topics: list[str], regex: str, exclude: str) -> str:
    """What a recorder of these settings records, in words: 'all topics', 'the topics
    '^/left/|^/diagnostics$' finds', '/a, /b and the topics 'x' finds', each with 'except
    those 'EXCLUDE' finds' when ``exclude`` is set."""
    found = f"the topics {regex!r} finds" if regex else ''
    named = ', '.join(topics)
    text = (f'{named} and {found}' if named and found else named or found or 'all topics')
    return text + (f' except those {exclude!r} finds' if exclude else '')


class RecorderNode(TvcNode):
    """Records the suite's topics into ``output``."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__('tvc_recorder', **node_kwargs)
        # a write past a file-size limit fails with EFBIG, as a full disk fails with ENOSPC,
        # instead of killing the process
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        self.output = declare(self, 'output', '', 'bag directory to create (it must not hold a '
                              'bag yet)')
        self.topics = [t for t in declare(self, 'topics', [''], 'topics to record; empty = all')
                       if t]
        self.regex = declare(self, 'regex', '', 'record only the topics this regular expression '
                             'finds (with topics: those too); empty = no such filter')
        self.exclude = declare(self, 'exclude', '^/rosout$|^/parameter_events$',
                               'regular expression of topics not to record')
        self.depth = declare(self, 'depth', 10000, 'history depth of the subscriptions: how many '
                             'messages per topic may wait while the recorder is busy',
                             low=1, high=1000000)
        self.discovery_s = declare(self, 'discovery_period_s', 0.2, 'how often to look for new '
                                   'topics [s]', low=0.01, high=60.0)
        self.poll_s = declare(self, 'poll_period_s', 0.005, 'how often queued messages are taken '
                              '[s]', low=0.0005, high=1.0)
        self.flush_s = declare(self, 'flush_period_s', 0.5, 'finish the open chunk at least this '
                               'often [s]', low=0.01, high=60.0)
        custom = declare(self, 'custom_data', '{}', "JSON object stored as the bag's custom_data")
        self.log_time = declare(self, 'log_time', 'receive', "'receive' (when DDS received each "
                                "message; the node clock with use_sim_time) or 'clock' (the "
                                'simulation time of the newest /clock received before it)',
                                choices=('receive', 'clock'))
        offset = declare(self, 'log_time_offset_ns', -1, 'added to the log times: -1 = on '
                         'simulation time (use_sim_time or log_time clock) the wall-clock time '
                         'at start (so the bag is dated; the stamps keep simulation time), '
                         'else 0', low=-1, high=2 ** 62)
        self.max_bag_size = declare(self, 'max_bag_size', 0, 'split the bag into a new file '
                                    'once the current one holds this many bytes (0: never)',
                                    low=0, high=2 ** 62)
        self.max_bag_duration = declare(self, 'max_bag_duration', 0, 'split the bag once a '
                                        'file spans this many seconds of log time (0: never)',
                                        low=0, high=2 ** 31)
        preset = declare(self, 'storage_preset_profile', '', 'rosbag2 mcap preset: none, '
                         'fastwrite, zstd_fast, zstd_small; empty: zstd chunks with CRCs')
        self.stats_file = declare(self, 'stats_file', '', 'write message counts and drops as JSON '
                                  'here on exit')
        if not self.output:
            raise ValueError('output: missing value; give the bag directory to create')
        try:
            custom_data = {str(k): v if isinstance(v, str) else json.dumps(v)
                           for k, v in json.loads(custom).items()}
        except (ValueError, AttributeError):
            raise ValueError(f'custom_data = {custom!r}: not a JSON object') from None
        try:
            self.regex_re = re.compile(self.regex) if self.regex else None
            self.exclude_re = re.compile(self.exclude) if self.exclude else None
        except re.error as exc:
            raise ValueError(f'regex or exclude: not a regular expression ({exc})') from None
        self.use_sim_time = bool(self.get_parameter('use_sim_time').value)
        if offset < 0:
            if self.log_time == 'clock':        # simulation time starts at 0 after this
                offset = time.time_ns()
            elif self.use_sim_time:
                offset = time.time_ns() - self.get_clock().now().nanoseconds
            else:
                offset = 0
        self.log_time_offset_ns = offset
        if offset:
            custom_data[LOG_TIME_OFFSET_KEY] = str(offset)
        try:
            self.writer = BagWriter(self.output, custom_data=custom_data,
                                    max_bag_size=self.max_bag_size,
                                    max_bag_duration_ns=self.max_bag_duration * 1_000_000_000,
                                    storage_preset_profile=preset)
        except BagError as exc:
            raise ValueError(f'output = {self.output!r}: {exc}') from None
        self._follow_the_epoch(custom_data)
        self.poller = Poller(self)
        self.subs = {}
        self.counts = {}
        self.drops = {}
        self.last_seq = {}           # topic -> last publication sequence number
        self.single_publisher = set()
        self.failure = ''            # why recording stopped early ('' while it goes on)
        self.recorded = set()        # topics written (the others are only read: /clock)
        self.first_cpu_s = None      # the process's CPU time at the first message
        self.sim_now_ns = 0          # log_time 'clock': the newest /clock received
        # the rig's /clock (a namespaced rig remaps it)
        self.clock_topic = self.resolve_topic_name(CLOCK_TOPIC)
        self.create_timer(self.discovery_s, self._discover, clock=self.steady)
        self.create_timer(self.flush_s, self._flush, clock=self.steady)
        self.create_timer(self.poll_s, self._take_all, clock=self.steady)
        self._discover()
        self.get_logger().info(f'recording {selection_text(self.topics, self.regex, self.exclude)}'
                               f' into {self.output}')

    def _wanted(self, name: str) -> bool:
        if (self.topics or self.regex_re is not None) and name not in self.topics and not (
                self.regex_re is not None and self.regex_re.search(name)):
            return False
        return not (self.exclude_re is not None and self.exclude_re.search(name))

    def _discover(self) -> None:
        if self.failure:
            return
        follow_clock = self.log_time == 'clock'
        for found in new_topics(self, self.subs, lambda n: self._wanted(n) or (
                follow_clock and n == self.clock_topic)):
            name = found.name
            if found.cls is None:
                self.get_logger().warning(f'{name}: type {found.type} not available, skipped')
                self.subs[name] = None
                continue
            qos = accepting_all(found.offered, self.depth)
            if not self._wanted(name):       # the clock the log times follow, not recorded
                self.subs[name] = self.poller.subscribe(found.cls, name, qos, raw=True)
                continue
            try:
                self.writer.add_topic(name, found.type, list(found.offered))
            except BagError as exc:
                self.get_logger().warning(f'{name}: {exc}; skipped')
                self.subs[name] = None
                continue
            reliable = all(q.reliability == 'reliable' for q in found.offered)
            self.recorded.add(name)
            self.counts[name] = 0
            self.drops[name] = 0
            if len(found.offered) == 1:
                self.single_publisher.add(name)
            self.subs[name] = self.poller.subscribe(found.cls, name, qos, raw=True)
            self.get_logger().info(f'recording {name} ({found.type}, '
                                   f'{"reliable" if reliable else "best effort"})')

    def _take_all(self) -> None:
        """Take every queued message of every topic (the subscriptions are polled: one timer
        wake-up records a burst; rclpy's executor costs tens of microseconds per message)."""
        if self.failure:
            return
        batch = []
        for topic, sub in self.subs.items():
            if sub is not None:
                batch.extend((info.get('received_timestamp') or 0, topic, data, info)
                             for data, info in sub.take())
        if not batch:
            return
        if self.first_cpu_s is None:
            self.first_cpu_s = time.process_time()
        by_clock = self.log_time == 'clock'
        if by_clock:             # in the order DDS received them, to follow /clock
            batch.sort(key=lambda m: m[0])
            now = 0
        else:                    # one reading of the node clock for the whole batch
            now = self.get_clock().now().nanoseconds
        offset = self.log_time_offset_ns
        try:
            for received, topic, data, info in batch:
                if by_clock:
                    if topic == self.clock_topic:
                        self._follow_clock(data)
                    log_ns = self.sim_now_ns
                else:
                    log_ns = now if self.use_sim_time else received or now
                if topic in self.recorded:
                    self._record(topic, data, info, log_ns + offset)
        except BagError as exc:
            self._stop_recording(exc)

    def _follow_clock(self, data: bytes) -> None:
        try:
            self.sim_now_ns = max(self.sim_now_ns, decode_clock(data))
        except CdrError as exc:
            self.get_logger().warning(f'/clock: {exc}', throttle_duration_sec=1.0)

    def _record(self, topic: str, data: bytes, info: dict, now: int) -> None:
        seq = info.get('publication_sequence_number')
        if seq and topic in self.single_publisher:
            # sequence numbers count per publisher: gaps are drops where there is only one
            last = self.last_seq.get(topic)
            if last is not None and seq > last + 1:
                self.drops[topic] += seq - last - 1
            if last is None or seq > last:
                self.last_seq[topic] = seq
        self.writer.write(topic, data, log_time_ns=now,
                          publish_time_ns=info.get('source_timestamp') or now)
        self.counts[topic] += 1

    def _flush(self) -> None:
        if self.failure:
            return
        try:
            self.writer.flush()
        except BagError as exc:
            self._stop_recording(exc)

    def _stop_recording(self, exc: BagError) -> None:
        """A write failed: stop for good, keep what is written, end the node with status 1."""
        self.failure = str(exc)
        self.get_logger().error(f'recording stopped: {exc}; the bag keeps what was written '
                                'before')
        if not self.finished.done():
            self.finished.set_result(1)

    def drain(self, quiet_s: float = 0.3, limit_s: float = 5.0) -> None:
        """Take what is still queued (until ``quiet_s`` without a message), before closing."""
        end = time.monotonic() + limit_s
        last_total, last_change = -1, time.monotonic()
        while time.monotonic() < end:
            time.sleep(0.02)
            self._take_all()
            total = sum(self.counts.values())
            if total != last_total:
                last_total, last_change = total, time.monotonic()
            elif time.monotonic() - last_change >= quiet_s:
                break

    def destroy_node(self) -> None:
        if not self.failure:
            self.drain()
        try:
            self.writer.close()
        except BagError as exc:
            if not self.failure:
                self._stop_recording(exc)
            else:
                self.get_logger().error(f'the bag could not be finished either: {exc}')
        self.poller.destroy()
        total = sum(self.counts.values())
        self.get_logger().info(f'bag closed: {total} messages, '
                               f'{sum(self.drops.values())} dropped, in {self.output}')
        self.write_stats(self.stats_file, {'messages': self.counts, 'drops': self.drops,
                                           'failure': self.failure,
                                           'cpu_at_first_message_s': self.first_cpu_s})
        super().destroy_node()

    def _follow_the_epoch(self, custom_data: dict) -> None:
        """A realtime run's record (custom_data ``tvc`` with an ``epoch_ns``) keeps scenario
        time 0 as the plant and the autopilot have it: ``epoch_ns`` here is postponed with
        theirs (by ``tvc hil`` when the controller arms late). It notes the time 0 the loops
        keep rather than keeping one, so it takes any later value while the bag is open."""
        try:
            record = json.loads(custom_data.get(CUSTOM_KEY, ''))
            epoch = int(record.get('epoch_ns') or 0)
        except (ValueError, TypeError, AttributeError):
            return
        if not epoch:
            return
        declare(self, 'epoch_ns', epoch, "realtime: scenario time 0 of the run's record "
                '(custom_data tvc epoch_ns), postponed with the plant\'s and the autopilot\'s',
                low=0, high=2**63 - 1, read_only=False)

        def put(ns: int) -> None:
            record['epoch_ns'] = ns
            self.writer.update_custom_data(CUSTOM_KEY, json.dumps(record))

        def problem(old: int, new: int, *_) -> str:
            if self.writer.closed:
                return 'epoch_ns: the bag is closed'
            return '' if new >= old else 'epoch_ns: scenario time 0 is only ever postponed'

        install_epoch_hook(self, lambda: int(record['epoch_ns']), put, 1, problem)


def main(args=None) -> None:
    main_for(RecorderNode, 'tvc_recorder', args)


if __name__ == '__main__':
    main()
