"""Brute-force protection for the operator password: a per-client failure count.

A client (an IP address) may get the password wrong ``free`` times (30); then
each further attempt waits: the client is refused with HTTP 429 and a
``Retry-After`` for ``base_s`` (1 s), and every wrong attempt after a wait
doubles it, up to ``max_s`` (15 min).  While a client waits, even the right
password is refused (else the 429s would tell a guess from the password).
A right password after the wait clears the count; a client with no failure
for ``forget_s`` is forgotten.  Other clients are not affected.

After the 30 free guesses, the next 10 take 17 minutes and then 4 an hour
are possible (about 100 a day), against the ~250 a second without it.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

__all__ = ["LoginThrottle"]


@dataclass
class _Client:
    failures: int = 0
    blocked_until: float = 0.0
    last_failure: float = 0.0


class LoginThrottle:
    """Counts wrong passwords per client; :meth:`retry_after` says how long one waits."""

    def __init__(self, free: int = 30, base_s: float = 1.0, max_s: float = 900.0,
                 forget_s: float = 3600.0, max_clients: int = 10000,
                 clock=time.monotonic):
        self.free, self.base_s, self.max_s = free, base_s, max_s
        self.forget_s, self.max_clients = forget_s, max_clients
        self.clock = clock
        self._clients: dict[str, _Client] = {}
        self._lock = threading.Lock()

    def retry_after(self, client: str) -> int:
        """Whole seconds the client must wait before its next attempt (0: go ahead)."""
        with self._lock:
            state = self._clients.get(client)
            if state is None:
                return 0
            wait = state.blocked_until - self.clock()
            return math.ceil(wait) if wait > 0 else 0

    def failed(self, client: str) -> None:
        """Count a wrong password from ``client``."""
        with self._lock:
            now = self.clock()
            state = self._clients.get(client)
            if state is None or now - state.last_failure > self.forget_s:
                self._prune(now)
                state = self._clients[client] = _Client()
            state.failures += 1
            state.last_failure = now
            over = state.failures - self.free
            if over >= 0:
                state.blocked_until = now + min(self.max_s, self.base_s * 2.0 ** over)

    def succeeded(self, client: str) -> None:
        """The right password from ``client``: its count starts again."""
        with self._lock:
            self._clients.pop(client, None)

    def _prune(self, now: float) -> None:
        if len(self._clients) < self.max_clients:
            return
        for key in [k for k, v in self._clients.items()
                    if now - v.last_failure > self.forget_s and v.blocked_until <= now]:
            del self._clients[key]
        while len(self._clients) >= self.max_clients:  # keep the most recent ones
            oldest = min(self._clients, key=lambda k: self._clients[k].last_failure)
            del self._clients[oldest]
