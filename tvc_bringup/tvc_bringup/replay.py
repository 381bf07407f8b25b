"""``tvc replay``: republish a bag's messages on their topics with their recorded timing.

As ``ros2 bag play`` (Jazzy) does, with its option names and meanings: each topic gets a
publisher with the QoS it was recorded with (``--qos-profile-overrides-path`` replaces it per
topic), messages go out as the recorded CDR bytes in log-time order, spaced by their log times
divided by ``-r/--rate``. ``--topics``, ``-e/--regex``, ``--exclude-topics`` and
``-x/--exclude-regex`` select topics, ``-m/--remap old:=new`` renames them, ``--start-offset``
starts that many seconds into the bag, ``--playback-duration`` stops after that much bag time,
``-l/--loop`` starts over at the end, ``-d/--delay`` waits before each pass.

``-p/--start-paused`` starts paused. Like rosbag2's player, the replay node (``/tvc_replay``)
serves ``~/pause``, ``~/resume``, ``~/toggle_paused``, ``~/play_next`` and ``~/is_paused``
(std_srvs/Trigger: rosbag2_interfaces cannot be built here), and on a terminal the keys do
the same: space pauses and resumes, the right arrow publishes the next message while paused,
the up and down arrows change the rate by 10 % (``--disable-keyboard-controls``).

``--clock [HZ]`` publishes /clock at HZ (40 by default, rosbag2's) from the playback clock, and
then does not replay the bag's own /clock (two clocks made time jump back and forth). The
playback clock is the bag's log time less its ``log_time_offset_ns`` (the clock of the stamps:
simulation time for tvc sim and lockstep bags), never goes backwards, and across ``--loop``
passes keeps counting on. A damaged bag ends with one line and exit status 2; a truncated one
replays up to its last complete chunk, with a warning.
"""

from __future__ import annotations

from dataclasses import dataclass
import gc
import itertools
import os
import re
import sys
import threading
import time

__all__ = ['verb_replay', 'replay', 'PlaybackClock', 'qos_overrides', 'ReplayResult',
           'LATE_TOLERANCE_S']

RATE_STEP = 1.1            # the arrow keys' rate factor (rosbag2: +-10 %)
# how far behind the bag's timing (wall time) a replay may fall before it says it cannot keep
# up: what a loaded two-core machine adds to a wake-up, at the rates it can keep (docs/ros2.md)
LATE_TOLERANCE_S = 0.05
CLOCK_EVERY = 256          # messages between two readings of the clock, at the least


def verb_replay(subparsers) -> None:
    from tvc_core.options import number
    p = subparsers.add_parser(
        'replay', help='republish a bag on its topics with the recorded timing',
        description='Republish the messages of a bag (from tvc hil, tvc sim --out or ros2 bag '
        'record) on their topics, with their recorded QoS and timing, like ros2 bag play '
        '(the same option names).')
    p.add_argument('bag', help='bag directory (or its .mcap file)')
    p.add_argument('-r', '--rate', type=number(float, 0.001, 1000.0), default=1.0,
                   help='speed factor (default 1.0)')
    p.add_argument('--topics', nargs='+', metavar='TOPIC', help='only these topics')
    p.add_argument('-e', '--regex', default='', metavar='REGEX',
                   help='only the topics this regular expression finds')
    p.add_argument('--exclude-topics', nargs='+', default=[], metavar='TOPIC',
                   help='not these topics')
    p.add_argument('-x', '--exclude-regex', default='', metavar='REGEX',
                   help='not the topics this regular expression finds')
    p.add_argument('-m', '--remap', nargs='+', default=[], metavar='OLD:=NEW',
                   help='publish topic OLD as NEW')
    p.add_argument('--qos-profile-overrides-path', metavar='FILE',
                   help='YAML {topic: {history, depth, reliability, durability}} replacing the '
                   'recorded QoS of those topics')
    p.add_argument('-l', '--loop', action='store_true', help='start again at the end')
    p.add_argument('--clock', type=number(float, 0.001, 100000.0, low_open=True, unit='Hz'),
                   nargs='?', const=40.0, default=0.0, metavar='HZ',
                   help='publish /clock at HZ (40 without a value) from the playback clock, '
                   "instead of the bag's /clock")
    p.add_argument('-d', '--delay', type=number(float, 0.0, 3600.0, unit='s'), default=0.0,
                   metavar='S', help='seconds to wait before each pass')
    p.add_argument('--start-offset', type=number(float, 0.0, 1e9, unit='s'), default=0.0,
                   metavar='S', help='start this many seconds into the bag')
    p.add_argument('--playback-duration', type=number(float, 0.0, 1e9, unit='s'), default=0.0,
                   metavar='S', help='stop after this many seconds of bag time (0: the end)')
    p.add_argument('-p', '--start-paused', action='store_true',
                   help='start paused (resume: space, or the ~/resume service)')
    p.add_argument('--disable-keyboard-controls', action='store_true',
                   help='no keys (space: pause/resume, right arrow: next message, up/down: '
                   'rate)')
    p.add_argument('--start-delay', type=number(float, 0.0, 3600.0, unit='s'), default=1.0,
                   metavar='S',
                   help='seconds to wait for subscribers before the first message (once)')
    p.set_defaults(func=_run)


def _offered(profile_yaml: str) -> list:
    """The QoS profiles a bag recorded for a topic (v8 integers or v9 names), as QosSpecs;
    a damaged or missing entry reads as rosbag2's defaults (reliable, volatile, depth 10)."""
    import yaml
    from tvc_core.interface import QosSpec
    try:
        profiles = yaml.safe_load(profile_yaml) or []
    except (ValueError, yaml.YAMLError, IndexError, TypeError, KeyError):
        profiles = []
    if not isinstance(profiles, list):
        profiles = []
    out = []
    for p in [p for p in profiles if isinstance(p, dict)] or [{}]:
        try:
            depth = int(p.get('depth', 10) or 10)
        except (TypeError, ValueError):
            depth = 10
        out.append(QosSpec(
            reliability='best_effort' if str(p.get('reliability')) in ('best_effort', '2')
            else 'reliable',
            durability='transient_local' if str(p.get('durability')) in ('transient_local', '1')
            else 'volatile', depth=max(1, depth)))
    return out


_POLICIES = {'history': ('keep_last', 'keep_all'), 'reliability': ('reliable', 'best_effort'),
             'durability': ('volatile', 'transient_local')}


def qos_overrides(path: str) -> dict:
    """{topic: QosSpec} of a ``--qos-profile-overrides-path`` file (rosbag2's format: a mapping
    of topic names to profiles with history, depth, reliability, durability; other policies are
    accepted and not applied). Bad input: UserError, one line."""
    import yaml
    from tvc_core.errors import UserError
    from tvc_core.interface import QosSpec
    try:
        with open(path, encoding='utf-8') as f:
            loaded = yaml.safe_load(f) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise UserError(f'--qos-profile-overrides-path {path}: cannot read it ({exc})') from None
    if not isinstance(loaded, dict):
        raise UserError(f'--qos-profile-overrides-path {path}: not a mapping of topics')
    out = {}
    for topic, profile in loaded.items():
        if not isinstance(profile, dict):
            raise UserError(f'{path}: {topic}: not a mapping of QoS policies')
        values = {}
        for key, allowed in _POLICIES.items():
            value = str(profile.get(key, allowed[0])).lower()
            if value not in allowed:
                raise UserError(f'{path}: {topic}.{key} = {value!r}: allowed '
                                + ', '.join(allowed))
            values[key] = value
        depth = profile.get('depth', 10)
        if isinstance(depth, bool) or not isinstance(depth, int) or depth < 1:
            raise UserError(f'{path}: {topic}.depth = {depth!r}: allowed an integer >= 1')
        out[str(topic)] = QosSpec(values['reliability'], values['durability'], depth,
                                  values['history'])
    return out


def _message_class(info):
    """The installed message class of a topic, or the one-line reason it cannot be replayed."""
    from tvc_ros.discovery import message_class
    cls = message_class(info.type) if isinstance(info.type, str) else None
    if cls is None:
        return None, f'{info.name}: type {info.type or "(none)"} not installed, not replayed'
    return cls, None


def _replayable(reader, wanted, explicit):
    """{topic: message class} of the topics to replay, and warnings about those left out.

    A topic is left out when its type is not installed, it is not serialized as cdr, or the
    bag's schema of it is unusable (not ros2msg, or does not parse). Left-out topics the user
    named, or nothing left to replay at all, are an error (BagError, one line).
    """
    from tvc_core.bag import BagError
    known = {t.name: t for t in reader.topics}
    classes, notes = {}, []
    for name in wanted:
        info = known[name]
        cls, why = _message_class(info)
        if cls is not None and info.serialization_format != 'cdr':
            cls, why = None, (f'{name}: serialized as {info.serialization_format!r}, not cdr, '
                              'not replayed')
        if cls is not None:
            problem = reader.schema_problem(name)
            if problem:
                cls, why = None, f'{problem}; {name} not replayed'
        if cls is None:
            if explicit:
                raise BagError(why)
            notes.append(why)
        else:
            classes[name] = cls
    if wanted and not classes:
        raise BagError(f'{reader.path}: no topic can be replayed ({notes[0]})')
    return classes, notes


def _selected(known, topics, regex, exclude_topics, exclude_regex, clock):
    """The topics to replay, in bag order, as ros2 bag play selects them; notes on those the
    generated clock replaces."""
    from tvc_core.errors import UserError
    try:
        include = re.compile(regex) if regex else None
        exclude = re.compile(exclude_regex) if exclude_regex else None
    except re.error as exc:
        raise UserError(f'--regex/--exclude-regex: not a regular expression ({exc})') from None
    missing = [t for t in (topics or []) if t not in known]
    if missing:
        raise UserError(f'topic {missing[0]} is not in the bag (it has: {", ".join(known)})')
    wanted = [t for t in known
              if (not topics and include is None) or t in (topics or [])
              or (include is not None and include.search(t))]
    wanted = [t for t in wanted if t not in exclude_topics
              and not (exclude is not None and exclude.search(t))]
    notes = []
    if clock:
        clocks = [t for t in wanted if known[t].type == 'rosgraph_msgs/msg/Clock']
        wanted = [t for t in wanted if t not in clocks]
        notes += [f'{t}: not replayed, --clock publishes the playback clock instead'
                  for t in clocks]
    return wanted, notes


class PlaybackClock:
    """Bag time as the wall clock runs it: a rate, pauses, steps; never backwards.

    ``now_ns()`` is the bag time (log time) that is playing. ``wait_until(t)`` returns once
    that time is reached, or at once for one message after :meth:`play_next` while paused.
    """

    def __init__(self, start_ns: int, rate: float, paused: bool = False) -> None:
        self._cond = threading.Condition()
        self._anchor_ns = start_ns            # bag time at the anchor
        self._anchor_wall = time.monotonic()
        self.rate = rate
        self.paused = paused
        self._steps = 0
        self.stopped = False
        self._paused_since = self._anchor_wall
        self.paused_total_s = 0.0          # wall seconds spent in the pauses that have ended

    def now_ns(self) -> int:
        with self._cond:
            return self._now()

    def _now(self) -> int:
        if self.paused:
            return self._anchor_ns
        return self._anchor_ns + int((time.monotonic() - self._anchor_wall) * 1e9 * self.rate)

    def _reanchor(self, bag_ns: int | None = None) -> None:
        self._anchor_ns = max(self._now(), bag_ns or 0)
        self._anchor_wall = time.monotonic()

    def pause(self) -> None:
        with self._cond:
            if not self.paused:
                self._reanchor()
                self.paused = True
                self._paused_since = time.monotonic()
            self._cond.notify_all()

    def resume(self) -> None:
        with self._cond:
            if self.paused:
                self._anchor_wall = time.monotonic()
                self.paused = False
                self.paused_total_s += self._anchor_wall - self._paused_since
            self._cond.notify_all()

    def toggle(self) -> None:
        if self.paused:
            self.resume()
        else:
            self.pause()

    def set_rate(self, rate: float) -> None:
        with self._cond:
            self._reanchor()
            self.rate = min(1000.0, max(0.001, rate))
            self._cond.notify_all()

    def play_next(self) -> bool:
        """Publish the next message now (only while paused, as rosbag2)."""
        with self._cond:
            if not self.paused:
                return False
            self._steps += 1
            self._cond.notify_all()
            return True

    def stop(self) -> None:
        with self._cond:
            self.stopped = True
            self._cond.notify_all()

    def start(self, bag_ns: int) -> None:
        """Play from ``bag_ns`` on, from now (the first message, after the start delay)."""
        with self._cond:
            self._anchor_ns = bag_ns
            self._anchor_wall = time.monotonic()
            self._cond.notify_all()

    def jump(self, bag_ns: int) -> None:
        """Carry on from ``bag_ns`` (a loop's next pass): later only, the clock goes on."""
        with self._cond:
            self._reanchor(bag_ns)

    def wait_until(self, bag_ns: int) -> bool:
        """Block until bag time ``bag_ns`` plays (or a step is asked for); False if stopped."""
        with self._cond:
            while not self.stopped:
                if self.paused and self._steps:
                    self._steps -= 1
                    self._anchor_ns = max(self._anchor_ns, bag_ns)     # the clock steps too
                    return True
                now = self._now()
                if not self.paused and now >= bag_ns:
                    return True
                wait = 0.1 if self.paused else min(0.1, (bag_ns - now) * 1e-9 / self.rate)
                self._cond.wait(wait)
            return False


@dataclass(frozen=True)
class ReplayResult:
    """What a replay published: ``messages``, the bag time they span (``bag_s``) and the wall
    time that took (``wall_s``, pauses and ``--delay`` left out), their ratio
    (``achieved_rate``), and how far the messages fell behind the bag's timing at most
    (``max_late_s``, wall seconds, where the clock was read)."""

    messages: int
    bag_s: float
    wall_s: float
    achieved_rate: float
    max_late_s: float


class Pace:
    """How the replay keeps the bag's timing: the wall time from the first message to the last
    (less pauses and delays), and the lateness seen, said once past :data:`LATE_TOLERANCE_S`."""

    def __init__(self, clock: PlaybackClock, log) -> None:
        self.clock, self.log = clock, log
        self.first = self.last = None        # (bag ns, wall s, paused s) of the first, the last
        self.idle_s = 0.0
        self.max_late_s = 0.0
        self.warned = False

    def idle(self, seconds: float) -> None:
        self.idle_s += seconds

    def published(self, due_ns: int) -> None:
        self.last = (due_ns, time.monotonic(), self.idle_s + self.clock.paused_total_s)
        if self.first is None:
            self.first = self.last

    def check(self, late_ns: int, due_ns: int) -> None:
        """The clock was at ``late_ns`` past a message's time (bag ns) when it went out."""
        late_s = late_ns * 1e-9 / self.clock.rate
        self.max_late_s = max(self.max_late_s, late_s)
        if late_s > LATE_TOLERANCE_S and not self.warned:
            self.warned = True
            into = 0.0 if self.first is None else (due_ns - self.first[0]) * 1e-9
            self.log(f'warning: cannot keep up with -r {self.clock.rate:g}: '
                     f'{1e3 * late_s:.0f} ms behind the bag\'s timing {into:.2f} s into it, '
                     'playing on as fast as it can (the last line gives the rate achieved)')

    def result(self, messages: int) -> ReplayResult:
        if self.first is None or self.last is self.first:
            return ReplayResult(messages, 0.0, 0.0, 0.0, self.max_late_s)
        bag_s = (self.last[0] - self.first[0]) * 1e-9
        wall_s = (self.last[1] - self.first[1]) - (self.last[2] - self.first[2])
        return ReplayResult(messages, bag_s, wall_s, bag_s / wall_s if wall_s > 0 else 0.0,
                            self.max_late_s)


def _keyboard(clock: PlaybackClock, log) -> threading.Thread | None:
    """rosbag2's keys on a terminal: space, right arrow, up and down arrows."""
    if not sys.stdin.isatty():
        return None
    import termios
    import tty
    fd = sys.stdin.fileno()
    old = termios.tcgetattr(fd)

    def loop():
        tty.setcbreak(fd)
        try:
            while not clock.stopped:
                import select
                ready, _, _ = select.select([fd], [], [], 0.2)
                if not ready:
                    continue
                key = os.read(fd, 3)
                if key == b' ':
                    clock.toggle()
                    log('paused' if clock.paused else 'resumed')
                elif key == b'\x1b[C':
                    clock.play_next()
                elif key in (b'\x1b[A', b'\x1b[B'):
                    clock.set_rate(clock.rate * (RATE_STEP if key == b'\x1b[A' else
                                                 1 / RATE_STEP))
                    log(f'rate {clock.rate:.3g}')
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, old)
    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    return thread


def _services(node, clock: PlaybackClock) -> None:
    """rosbag2 player's control services, as std_srvs/Trigger."""
    from std_srvs.srv import Trigger

    def serve(action, text):
        def handle(request, response):
            result = action()
            response.success = True if result is None else bool(result)
            response.message = text() if callable(text) else text
            return response
        return handle
    for name, action, text in (
            ('pause', clock.pause, 'paused'), ('resume', clock.resume, 'resumed'),
            ('toggle_paused', clock.toggle, lambda: 'paused' if clock.paused else 'resumed'),
            ('play_next', clock.play_next, 'next message published (while paused)'),
            ('is_paused', lambda: clock.paused, lambda: str(clock.paused).lower())):
        node.create_service(Trigger, f'~/{name}', serve(action, text))


def replay(bag: str, rate: float = 1.0, topics: list[str] | None = None, loop: bool = False,
           clock: float = 0.0, start_delay: float = 1.0, log=print, *, regex: str = '',
           exclude_topics: tuple = (), exclude_regex: str = '', remap: tuple = (),
           qos_overrides_path: str | None = None, delay: float = 0.0,
           start_offset: float = 0.0, playback_duration: float = 0.0,
           start_paused: bool = False, keyboard: bool = True) -> 'ReplayResult':
    """Replay ``bag``; what was published, and at what rate. ``clock``: the /clock rate
    in Hz (0: none; ``True`` is 40 Hz). Falling more than :data:`LATE_TOLERANCE_S` behind the
    bag's timing is said once, through ``log``."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from tvc_core.bag import BagError, log_time_offset_ns, open_bag
    from tvc_core.errors import UserError
    from tvc_ros.qos import qos_profile, serving_all
    from tvc_ros.runner import ros_environment
    if not rate > 0.0:
        raise UserError(f'--rate {rate}: must be positive')
    clock_hz = 40.0 if clock is True else float(clock or 0.0)
    for rule in remap:
        if ':=' not in rule:
            raise UserError(f'--remap {rule!r}: expected OLD:=NEW')
    overrides = qos_overrides(qos_overrides_path) if qos_overrides_path else {}
    reader, opened = open_bag(bag, nothing_to='replay')
    known = {t.name: t for t in reader.topics}
    wanted, clock_notes = _selected(known, topics, regex, exclude_topics, exclude_regex,
                                    clock_hz)
    classes, notes = _replayable(reader, wanted, explicit=bool(topics))
    for note in opened + notes + clock_notes:     # only once no error can come first
        log(f'warning: {note}' if note not in clock_notes else note)
    offset_ns = log_time_offset_ns(reader)
    start_ns = (reader.start_time_ns or 0) + int(start_offset * 1e9)
    end_ns = start_ns + int(playback_duration * 1e9) if playback_duration else None
    ros_environment()
    ros_args = ['--ros-args'] + [a for rule in remap for a in ('-r', rule)] \
        if remap else None
    context = rclpy.Context()
    rclpy.init(args=['tvc_replay'] + ros_args if ros_args else None, context=context)
    node = rclpy.create_node('tvc_replay', context=context)
    playback = PlaybackClock(start_ns, rate, paused=start_paused)
    pace = Pace(playback, log)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    pubs = {}
    published = 0
    clock_thread = None
    try:
        for name, cls in classes.items():
            qos = qos_profile(overrides[name]) if name in overrides else \
                serving_all(_offered(known[name].offered_qos_profiles))
            try:
                pubs[name] = node.create_publisher(cls, name, qos)
            except Exception as exc:    # noqa: BLE001 - e.g. a topic name rclpy rejects
                log(f'warning: {name}: cannot publish ({type(exc).__name__}: {exc}), '
                    'not replayed')
        _services(node, playback)
        spinner.start()
        if keyboard:
            _keyboard(playback, log)
        if clock_hz:
            from rosgraph_msgs.msg import Clock
            from tvc_core.interface import CLOCK_TOPIC
            clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, 10)

            def tick():
                last = -1
                while not playback.stopped and context.ok():
                    now = max(0, playback.now_ns() - offset_ns)
                    if now > last:           # never backwards, never the same twice
                        msg = Clock()
                        msg.clock.sec, msg.clock.nanosec = divmod(now, 1_000_000_000)
                        clock_pub.publish(msg)
                        last = now
                    time.sleep(1.0 / clock_hz)
            clock_thread = threading.Thread(target=tick, daemon=True)
        time.sleep(start_delay)
        publish = {name: pub.publish for name, pub in pubs.items()}
        # the first chunk is read before the clock starts, so the first message is not late
        messages = iter(reader.messages(list(publish)))
        pending = next(messages, None)
        # what exists now (modules, the node) stays out of the collector's full passes: one
        # over it all holds the replay some 15 ms
        gc.freeze()
        playback.start(start_ns)
        if start_paused:
            log('paused: press space (or call /tvc_replay/resume) to play, the right arrow '
                '(/tvc_replay/play_next) for one message')
        if clock_thread is not None:
            clock_thread.start()
        shift = 0                                  # bag time of this pass - log time
        while True:
            if delay:
                time.sleep(delay)
                pace.idle(delay)
            span_end = start_ns
            played = -1             # bag time known to be playing: what is due by it goes out
            if pending is not None:
                messages = itertools.chain([pending], messages)
                pending = None
            for m in messages:
                if m.log_time_ns < start_ns:
                    continue
                if end_ns is not None and m.log_time_ns > end_ns:
                    break
                due = m.log_time_ns + shift
                # the clock is asked for a message that may not be due yet, for each while
                # paused (one per step) and every CLOCK_EVERY messages (to see how late they
                # are); a burst that is due goes out at once
                if due > played or playback.paused or not published % CLOCK_EVERY:
                    if not playback.wait_until(due) or not context.ok():
                        return pace.result(published)
                    played = playback.now_ns()
                    pace.check(played - due, due)
                publish[m.topic](m.data)
                published += 1
                pace.published(due)
                span_end = m.log_time_ns
            if not loop:
                break
            # the next pass plays on a later bag time: the clock keeps going forward
            shift += span_end - start_ns + 1
            messages = iter(reader.messages(list(publish)))
            pending = next(messages, None)
            playback.jump(start_ns + shift)
        result = pace.result(published)
        playback.pause()             # the clock stops with the last message
        for p in pubs.values():      # let reliable subscribers take the tail
            p.wait_for_all_acked(rclpy.duration.Duration(seconds=2.0))
    except (KeyboardInterrupt, ExternalShutdownException):
        result = pace.result(published)
    except BagError:
        raise
    finally:
        gc.unfreeze()
        playback.stop()                  # ends the clock thread, then the executor's
        if clock_thread is not None and clock_thread.is_alive():
            clock_thread.join(timeout=2.0)
        executor.shutdown(timeout_sec=2.0)
        if spinner.is_alive():
            spinner.join(timeout=2.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return result


def _run(args) -> int:
    result = replay(args.bag, args.rate, args.topics, args.loop, args.clock, args.start_delay,
                    log=lambda s: print(s, file=sys.stderr), regex=args.regex,
                    exclude_topics=tuple(args.exclude_topics), exclude_regex=args.exclude_regex,
                    remap=tuple(args.remap), qos_overrides_path=args.qos_profile_overrides_path,
                    delay=args.delay, start_offset=args.start_offset,
                    playback_duration=args.playback_duration, start_paused=args.start_paused,
                    keyboard=not args.disable_keyboard_controls)
    print(f'replayed {result.messages} messages from {args.bag}' + (
        f': {result.bag_s:.3f} s of the bag in {result.wall_s:.3f} s, rate '
        f'{result.achieved_rate:.3g} (-r {args.rate:g}), at most '
        f'{1e3 * result.max_late_s:.1f} ms behind its timing' if result.wall_s > 0.0 else ''))
    return 0
