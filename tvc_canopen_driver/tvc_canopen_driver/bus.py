"""The CAN bus of the suite, and what both ends of a PDO share (ROS-free).

* :func:`open_network`: a ``canopen.Network`` on any python-can interface -- ``socketcan`` on
  ``can0``, ``pcan``, ``kvaser`` on a bench, or ``socketcand`` (``HOST:PORT/CHANNEL``).
* :func:`serve`: a CAN bus that separate processes on this machine share without a CAN
  adapter and without traffic off loopback. python-can's ``virtual`` bus reaches only its own
  process, ``udp_multicast`` sends to a multicast group, and there is no vcan kernel module
  here, so the server speaks socketcand's TCP protocol on 127.0.0.1 only: every frame a
  client sends goes to every other client, and to a log in candump's format when asked
  (python-can's ``Logger``: ``.log``; ``.asc``, ``.blf``, ``.csv`` by the suffix). The
  clients are python-can's own ``socketcand`` interface, which on a bench also reaches a
  real SocketCAN bus through the socketcand daemon on a Linux host.

  Written by hand (a single-threaded selector loop, no threads per client) in place of
  python-can-remote, which was tried first: its server-side periodic tasks cannot be
  modified (0.3.0: ``CyclicSendTask.modify_data`` calls ``super(self)``, which killed the
  simulated drive's receive thread at its first NMT command) and run on in the server after
  their client was killed -- a dead drive would go on sending its heartbeat, and the
  driver's heartbeat consumer could not see it die. Round trips: tvc_canopen_driver/README.md.
* :class:`PdoCodec`: one PDO's mapping as a ``struct`` format, so a PDO is packed and unpacked
  in one call at the cycle rate (the mapping itself is configured by SDO through canopen).

``python -m tvc_canopen_driver.bus --port P [--log FILE]`` runs the server.
"""

from __future__ import annotations

import argparse
import ipaddress
import math
import socket
import struct
import sys
import threading
from typing import Sequence

from tvc_core.errors import UserError

__all__ = ['open_network', 'serve', 'PdoCodec', 'free_port', 'bus_channel', 'BusError',
           'DEFAULT_BUS_CHANNEL', 'LOOPBACK']

LOOPBACK = '127.0.0.1'
DEFAULT_BUS_CHANNEL = 'tvc'          # name of the virtual bus behind the server


class BusError(UserError):
    """The CAN bus cannot be opened or served, or a PDO mapping is not one the suite packs."""


def bus_channel(port: int, host: str = LOOPBACK, channel: str = DEFAULT_BUS_CHANNEL) -> str:
    """The ``can_channel`` of the suite's bus server (interface ``socketcand``)."""
    return f'{host}:{port}/{channel}'


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port free on ``host`` now (for a server started right after)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def open_network(interface: str, channel: str, bitrate: int):
    """A connected ``canopen.Network`` on python-can ``interface``/``channel``; BusError with
    one line if the interface cannot be opened. For ``socketcand`` the channel is
    ``HOST:PORT/CHANNEL`` (the suite's bus server, or socketcand on a Linux host with a CAN
    adapter)."""
    import can
    import canopen
    network = canopen.Network()
    try:
        if interface == 'socketcand':
            network.bus = _socketcand_bus(channel)
            network.connect()
        else:
            kwargs = {'interface': interface, 'channel': channel}
            if bitrate and interface != 'virtual':
                kwargs['bitrate'] = bitrate
            network.connect(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError, TimeoutError) as exc:
        raise BusError(f'CAN interface {interface!r} channel {channel!r} cannot be opened: '
                       f'{exc}') from None
    return network


def _socketcand_bus(channel: str):
    """python-can's socketcand client on ``HOST:PORT/CHANNEL``, low-latency TCP, with its
    sends serialised: canopen, the heartbeat thread and the cycle all send on one socket."""
    import can
    from can.interfaces.socketcand import SocketCanDaemonBus
    address, _, name = channel.partition('/')
    host, _, port = address.rpartition(':')
    if not host or not port.isdigit() or not name:
        raise ValueError('expected HOST:PORT/CHANNEL')

    class SerialisedSocketcandBus(SocketCanDaemonBus):
        def __init__(self) -> None:
            self._send_lock = threading.Lock()
            super().__init__(name, host, int(port), tcp_tune=True)

        def send(self, msg: can.Message, timeout=None) -> None:
            with self._send_lock:
                super().send(msg, timeout)

    return SerialisedSocketcandBus()


_RAW_GRACE_S = 0.05


class _Client:
    __slots__ = ('sock', 'fileno', 'inbox', 'outbox', 'raw_from')

    def __init__(self, sock) -> None:
        self.sock, self.fileno, self.inbox, self.outbox = sock, sock.fileno(), b'', bytearray()
        self.raw_from = math.inf         # frames go to this client from this time on


def _frame(text: bytes, now: float) -> tuple[bytes, int, bytes] | None:
    """(``< frame ... >`` line, id, data) of a ``< send id dlc b0 b1 ... >`` command."""
    parts = text[7:-2].split()            # b'< send ' ... b' >'
    try:
        can_id, dlc = int(parts[0], 16), int(parts[1], 16)
        data = bytes(int(b, 16) for b in parts[2:2 + dlc])
    except (IndexError, ValueError):
        return None
    ident = b'%08X' % can_id if len(parts[0]) > 3 else b'%03X' % can_id
    return b'< frame %s %.6f %s >' % (ident, now, data.hex().encode()), can_id, data


def serve(port: int, host: str = LOOPBACK, log_path: str = '',
          channel: str = DEFAULT_BUS_CHANNEL) -> None:
    """Serve a CAN bus to python-can ``socketcand`` clients on ``host``:``port`` until
    SIGINT/SIGTERM: every frame one client sends goes to every other client, as on a bus;
    every frame goes to ``log_path`` too when given."""
    import selectors
    import signal
    import time
    if not ipaddress.ip_address(host).is_loopback:
        raise BusError(f'bus server host {host}: only a loopback address is allowed')
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    listener.bind((host, port))
    listener.listen(16)
    listener.setblocking(False)
    sel = selectors.DefaultSelector()
    sel.register(listener, selectors.EVENT_READ, None)
    clients: dict[int, _Client] = {}
    logger = None
    if log_path:
        import can
        logger = can.Logger(log_path)
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopping.append(1))

    def drop(c: _Client) -> None:
        if clients.pop(c.fileno, None) is not None:
            sel.unregister(c.sock)
            c.sock.close()

    def flush(c: _Client) -> None:
        if c.fileno not in clients:
            return
        try:
            sent = c.sock.send(c.outbox)
        except BlockingIOError:
            sent = 0
        except OSError:
            drop(c)
            return
        del c.outbox[:sent]
        sel.modify(c.sock, selectors.EVENT_READ | (selectors.EVENT_WRITE if c.outbox else 0), c)

    print(f'CAN bus server (socketcand protocol) on {host}:{port}, channel {channel}'
          + (f', logging to {log_path}' if log_path else ''), flush=True)
    try:
        while not stopping:
            for key, events in sel.select(timeout=0.2):
                if key.data is None:
                    sock, _ = listener.accept()
                    sock.setblocking(False)
                    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    c = _Client(sock)
                    clients[sock.fileno()] = c
                    sel.register(sock, selectors.EVENT_READ, c)
                    c.outbox += b'< hi >'
                    flush(c)
                    continue
                c = key.data
                if events & selectors.EVENT_WRITE:
                    flush(c)
                if not events & selectors.EVENT_READ or c.fileno not in clients:
                    continue
                try:
                    chunk = c.sock.recv(65536)
                except OSError:
                    chunk = b''
                if not chunk:
                    drop(c)
                    continue
                c.inbox += chunk
                now = time.time()
                while True:
                    end = c.inbox.find(b'>')
                    if end < 0:
                        if len(c.inbox) > 4096:
                            c.inbox = b''     # not the protocol: forget it
                        break
                    line, c.inbox = c.inbox[c.inbox.find(b'<'):end + 1], c.inbox[end + 1:]
                    if line.startswith(b'< send '):
                        frame = _frame(line, now)
                        if frame is None:
                            continue
                        for other in list(clients.values()):
                            if other is not c and now >= other.raw_from:
                                other.outbox += frame[0]
                                flush(other)
                        if logger is not None:
                            import can
                            logger(can.Message(timestamp=now, arbitration_id=frame[1],
                                               data=frame[2], is_extended_id=frame[1] > 0x7FF,
                                               channel=channel))
                    elif line.startswith(b'< open ') or line == b'< rawmode >':
                        c.outbox += b'< ok >'
                        flush(c)
                        if line == b'< rawmode >':
                            # python-can's client reads its "< ok >" alone: no frame may
                            # follow in the same segment
                            c.raw_from = min(c.raw_from, now + _RAW_GRACE_S)
    finally:
        for c in list(clients.values()):
            drop(c)
        listener.close()
        if logger is not None:
            logger.stop()


_FORMATS = {(8, True): 'b', (8, False): 'B', (16, True): 'h', (16, False): 'H',
            (32, True): 'i', (32, False): 'I'}


class PdoCodec:
    """Pack and unpack one PDO of byte-aligned 8/16/32-bit entries.

    Parameters
    ----------
    entries : sequence of (index, subindex, bits)
        The mapping, in order.
    od : canopen.ObjectDictionary
        Where the entries' data types (signedness) come from.
    """

    def __init__(self, entries: Sequence[tuple[int, int, int]], od) -> None:
        from canopen.objectdictionary.datatypes import SIGNED_TYPES
        fmt = '<'
        self.entries = tuple(entries)
        for index, sub, bits in self.entries:
            try:
                obj = od[index]
                obj = obj[sub] if not hasattr(obj, 'data_type') else obj
            except KeyError:
                raise BusError(f'PDO maps 0x{index:04X}:{sub:02X}, which the object dictionary '
                               'does not have') from None
            code = _FORMATS.get((bits, obj.data_type in SIGNED_TYPES))
            if code is None:
                raise BusError(f'PDO maps 0x{index:04X}:{sub:02X} with {bits} bits: only '
                               'byte-aligned 8, 16 and 32-bit entries are supported')
            fmt += code
        self.struct = struct.Struct(fmt)
        if self.struct.size > 8:
            raise BusError(f'PDO mapping of {self.struct.size} bytes: a CAN frame holds 8')

    def pack(self, *values: int) -> bytes:
        return self.struct.pack(*values)

    def unpack(self, data: bytes) -> tuple:
        if len(data) != self.struct.size:
            raise BusError(f'PDO of {len(data)} bytes, {self.struct.size} mapped')
        return self.struct.unpack(data)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='python -m tvc_canopen_driver.bus',
                                description='Serve a CAN bus to python-can socketcand '
                                'clients on this machine (127.0.0.1 only).')
    p.add_argument('--port', type=int, required=True)
    p.add_argument('--host', default=LOOPBACK)
    p.add_argument('--log', default='', metavar='FILE',
                   help='log every frame (.log: candump format; .asc, .blf, .csv)')
    args = p.parse_args(argv)
    from tvc_core.timing import realtime_priority
    realtime_priority()
    try:
        serve(args.port, args.host, args.log)
    except (BusError, OSError) as exc:
        print(f'tvc CAN bus: error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
