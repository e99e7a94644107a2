"""A TCP client thread that keeps a session with a device going: the base of the headset's links.

A headset on Wi-Fi drops and comes back; nothing on the simulation's thread may wait for it.
``ReconnectingClient`` runs ``_session()`` on its own thread until ``close()``; when a session
ends on a failure (refused, reset, timed out, or a reply out of step with the protocol) it
connects again after a backoff that doubles from ``RECONNECT_MIN`` to ``RECONNECT_MAX`` and
starts over at the minimum after a session that got going. ``connect()`` opens a socket that
``close()`` can shut to end a blocked read; ``close()`` first calls ``_wake()``, which a
session that must say goodbye (remove what it drew) overrides to be told, then waits for the
thread.
"""

from __future__ import annotations

import socket
import threading

RECONNECT_MIN, RECONNECT_MAX = 0.25, 4.0  # s, the backoff between connection attempts


class ReconnectingClient:
    """The thread (module docstring); a subclass writes ``_session()`` and calls ``start()``."""

    def __init__(self, name: str):
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._socket: socket.socket | None = None
        self.connections = 0  # sessions started (a reconnection counts one more)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def close(self, timeout: float = 2.0) -> None:
        """Ends the session (``_wake()`` first) and the thread."""
        self._stop.set()
        self._wake()
        self._thread.join(timeout=timeout)
        self._shut()  # a session that did not end in time
        self._thread.join(timeout=timeout)

    def connect(self, host: str, port: int, timeout: float) -> socket.socket:
        """A connected socket that ``close()`` shuts (``timeout`` for connecting and reads)."""
        sock = socket.create_connection((host, port), timeout=timeout)
        with self._lock:
            self._socket = sock
        return sock

    def _session(self) -> None:
        raise NotImplementedError

    def _wake(self) -> None:
        self._shut()

    def _shut(self) -> None:
        with self._lock:
            if self._socket is not None:
                self._socket.close()

    def _run(self) -> None:
        backoff = RECONNECT_MIN
        while not self._stop.is_set():
            try:
                self._session()
                backoff = RECONNECT_MIN  # it got going: the next failure starts over
            except (OSError, ConnectionError):
                pass
            finally:
                self._shut()
                with self._lock:
                    self._socket = None
            self._stop.wait(backoff)
            backoff = min(2.0 * backoff, RECONNECT_MAX)


def receive(sock: socket.socket, n: int) -> bytes:
    """Exactly ``n`` bytes from ``sock`` (ConnectionError if it closes first)."""
    chunks, left = [], n
    while left:
        chunk = sock.recv(left)
        if not chunk:
            raise ConnectionError("the headset closed the connection")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)
