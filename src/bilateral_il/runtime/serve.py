"""The policy server a real robot's real-time loop talks to (`bil serve`).

Protocol (TCP, little-endian, one connection = one episode, its own policy state):

    request   b"R"                                  reset the policy (start of an episode)
              b"S" + uint32 t + float64[3·joints]   the follower state (θ, ω, τ per joint, SI) at model step t
    reply     b"C" + float64[3·joints]              the leader command for step t+1 (SI)
              b"E" + uint16 n + n bytes UTF-8       an error (bad message); the connection stays open
              b"X"                                  stop: no state arrived within the watchdog time

The loop sends a state every model period (20 ms); if none arrives within `watchdog_s`, the server replies
b"X" once and resets the policy, so a robot whose loop stalled is told to stop before it resumes.
"""

from __future__ import annotations

import socket
import socketserver
import struct
import threading
from pathlib import Path

import numpy as np

from .policy import Policy

RESET, STATE, COMMAND, ERROR, STOP = b"R", b"S", b"C", b"E", b"X"


def state_message(t: int, state: np.ndarray) -> bytes:
    return STATE + struct.pack("<I", t) + np.asarray(state, "<f8").tobytes()


def read_exact(sock: socket.socket, n: int) -> bytes | None:
    """n bytes, or None if the peer closed first; on a socket timeout, what arrived (shorter than n)."""
    buf = b""
    try:
        while len(buf) < n:
            chunk = sock.recv(n - len(buf))
            if not chunk:
                return None
            buf += chunk
    except socket.timeout:
        pass
    return buf


def read_reply(sock: socket.socket, n_values: int) -> tuple[bytes, object]:
    kind = read_exact(sock, 1)
    if kind == COMMAND:
        return kind, np.frombuffer(read_exact(sock, 8 * n_values), "<f8")
    if kind == ERROR:
        (n,) = struct.unpack("<H", read_exact(sock, 2))
        return kind, read_exact(sock, n).decode()
    return kind, None


MESSAGE_TIMEOUT_S = 0.02  # the rest of a message arrives within one model period, or it was too short


class _Handler(socketserver.BaseRequestHandler):
    def handle(self):
        server: PolicyServer = self.server  # type: ignore[assignment]
        policy = Policy(server.run, server.checkpoint)
        width = 3 * policy.n
        need = 4 + 8 * width
        sock = self.request
        armed = False  # the watchdog runs once the loop has sent its first state
        while True:
            sock.settimeout(server.watchdog_s if armed else None)
            try:
                kind = sock.recv(1)
            except socket.timeout:
                sock.sendall(STOP)  # the loop went quiet: tell the robot to stop; the next episode starts over
                policy.reset()
                armed = False
                continue
            if not kind:
                return
            if kind == RESET:
                policy.reset()
                continue
            if kind != STATE:
                self._error(f"unknown message type {kind!r}: expected R or S")
                continue
            sock.settimeout(MESSAGE_TIMEOUT_S)
            body = read_exact(sock, need)
            if body is None:
                return
            if len(body) != need:
                self._error(f"state message of {1 + len(body)} bytes, expected {1 + need} (S, uint32 t, {width} float64)")
                continue
            t = struct.unpack("<I", body[:4])[0]
            state = np.frombuffer(body[4:], "<f8")
            if not np.all(np.isfinite(state)):
                self._error(f"state at step {t} holds non-finite values")
                continue
            sock.sendall(COMMAND + policy.step(state, t).astype("<f8").tobytes())
            armed = True

    def _error(self, message: str) -> None:
        data = message.encode()
        self.request.sendall(ERROR + struct.pack("<H", len(data)) + data)


class PolicyServer(socketserver.ThreadingTCPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, run: Path, host: str = "127.0.0.1", port: int = 8765, checkpoint: int | None = None,
                 watchdog_s: float = 0.1):
        Policy(run, checkpoint)  # fail now on a bad run folder, not in the first connection
        self.run, self.checkpoint, self.watchdog_s = Path(run), checkpoint, watchdog_s
        super().__init__((host, port), _Handler)

    def serve_in_background(self) -> threading.Thread:
        thread = threading.Thread(target=self.serve_forever, daemon=True)
        thread.start()
        return thread
