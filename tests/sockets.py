"""The IP sockets of processes, from /proc: what ``ss -uanp`` and ``ss -tanp`` show, per process.

A socket's local address says where it listens or sends from: 127.0.0.1 (or ::1) is this
machine only, 0.0.0.0 every interface, any other address one interface.
"""

from __future__ import annotations

from dataclasses import dataclass
import ipaddress
import os
import socket
import struct

__all__ = ['Socket', 'sockets_of', 'is_loopback']

_TABLES = (('udp', socket.AF_INET), ('udp6', socket.AF_INET6), ('tcp', socket.AF_INET),
           ('tcp6', socket.AF_INET6))
_TCP_LISTEN = '0A'


@dataclass(frozen=True)
class Socket:
    """One IP socket of a process: ``proto`` ('udp', 'tcp', 'udp6', 'tcp6'), its local
    address and port, and for TCP whether it listens."""

    pid: int
    proto: str
    address: str
    port: int
    listening: bool = False

    def __str__(self) -> str:
        return f'{self.proto} {self.address}:{self.port} (pid {self.pid})'


def _address(hex_addr: str, family: int) -> str:
    raw = bytes.fromhex(hex_addr)
    # /proc/net prints the address as host-order 32-bit words
    words = struct.unpack(f'<{len(raw) // 4}I', raw)
    return socket.inet_ntop(family, struct.pack(f'>{len(words)}I', *words))


def _inodes(pid: int) -> set[int]:
    out = set()
    try:
        for fd in os.listdir(f'/proc/{pid}/fd'):
            try:
                link = os.readlink(f'/proc/{pid}/fd/{fd}')
            except OSError:
                continue
            if link.startswith('socket:['):
                out.add(int(link[8:-1]))
    except OSError:            # the process has gone
        pass
    return out


def sockets_of(pids) -> list[Socket]:
    """The IP sockets the processes ``pids`` hold now (of this network namespace)."""
    owner = {}
    for pid in pids:
        for inode in _inodes(pid):
            owner[inode] = pid
    out = []
    for name, family in _TABLES:
        try:
            with open(f'/proc/net/{name}', encoding='ascii') as f:
                lines = f.readlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            inode = int(fields[9])
            if inode not in owner:
                continue
            addr, port = fields[1].split(':')
            out.append(Socket(owner[inode], name, _address(addr, family), int(port, 16),
                              name.startswith('tcp') and fields[3] == _TCP_LISTEN))
    return out


def is_loopback(s: Socket) -> bool:
    ip = ipaddress.ip_address(s.address)
    mapped = getattr(ip, 'ipv4_mapped', None)
    return (mapped or ip).is_loopback
