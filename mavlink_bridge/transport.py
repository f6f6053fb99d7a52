"""The built-in vehicle's byte links: PX4-style UDP, ArduPilot-style TCP, with faults.

Only loopback is used by tests. Faults act on the vehicle's outgoing packets: a fixed
delay, drop / duplicate / reorder probabilities (seeded), and freeze (nothing leaves,
nothing is read: a vehicle that stopped answering).
"""

from __future__ import annotations

import heapq
import random
import socket
from dataclasses import dataclass

__all__ = ["UdpLink", "TcpServerLink", "Faults", "FaultyOutbox"]


class UdpLink:
    """Bound to the vehicle's port; sends to the API port, or to whoever wrote last."""

    def __init__(self, host: str, listen_port: int, remote_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, listen_port))
        self.sock.setblocking(False)
        self.remote = (host, remote_port)

    def recv(self) -> bytes:
        chunks = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # an ICMP from an earlier send: nobody listening yet
                continue
            self.remote = addr
            chunks.append(data)
        return b"".join(chunks)

    def send(self, buf: bytes) -> None:
        try:
            self.sock.sendto(buf, self.remote)
        except OSError:
            pass  # nobody listening: UDP telemetry is simply lost

    def close(self) -> None:
        self.sock.close()


class TcpServerLink:
    """ArduPilot SITL's serial-over-TCP: one client at a time, replaced by a newer one."""

    def __init__(self, host: str, port: int) -> None:
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((host, port))
        self.server.listen(1)
        self.server.setblocking(False)
        self.client: socket.socket | None = None

    def _accept(self) -> None:
        try:
            conn, _ = self.server.accept()
        except (BlockingIOError, InterruptedError):
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if self.client is not None:
            self.client.close()
        self.client = conn

    def recv(self) -> bytes:
        self._accept()
        if self.client is None:
            return b""
        chunks = []
        while True:
            try:
                data = self.client.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                data = b""
            if not data:
                self.client.close()
                self.client = None
                break
            chunks.append(data)
        return b"".join(chunks)

    def send(self, buf: bytes) -> None:
        if self.client is None:
            return
        try:
            self.client.sendall(buf)
        except OSError:
            self.client.close()
            self.client = None

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        self.server.close()


@dataclass
class Faults:
    delay_s: float = 0.0
    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    freeze_after_s: float | None = None
    seed: int = 0


class FaultyOutbox:
    """Packets leave through here; the faults decide when (or whether, or twice)."""

    def __init__(self, link, faults: Faults) -> None:
        self.link, self.faults = link, faults
        self.rng = random.Random(faults.seed)
        self.queue: list[tuple[float, int, bytes]] = []
        self.n = 0
        self.dropped = 0

    def write(self, buf: bytes, now_s: float) -> None:
        f = self.faults
        if f.drop and self.rng.random() < f.drop:
            self.dropped += 1
            return
        copies = 2 if f.duplicate and self.rng.random() < f.duplicate else 1
        for _ in range(copies):
            # a reordered packet is held back 5-30 ms longer, so later ones overtake it
            extra = self.rng.uniform(0.005, 0.03) if f.reorder and self.rng.random() < f.reorder else 0.0
            self.n += 1
            heapq.heappush(self.queue, (now_s + f.delay_s + extra, self.n, bytes(buf)))

    def flush(self, now_s: float) -> None:
        while self.queue and self.queue[0][0] <= now_s:
            self.link.send(heapq.heappop(self.queue)[2])
