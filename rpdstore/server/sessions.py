"""The editor's sessions and banners as signed cookies: nothing kept in a process.

A session is a cookie the server signed (HMAC-SHA256) holding a random session
id, the name given at login, when it was issued and when it was last seen.
Any process that knows the server's token checks it: sessions survive a
restart and work across ``serve --workers N``.  The signing key is derived
from the token, so a new token (delete the token file, restart) logs
everybody out.  The form (CSRF) token is derived from the session id, so it
needs no storage either and stays the same while the cookie is refreshed.

A session ends after :data:`IDLE` without a page seen, or :data:`LIFETIME`
after login, whichever comes first.  Logging out records the session id as
revoked: in a small file (``serve`` uses the token file's name plus
``.revoked``) that every process rereads when it changes, so the logout holds
across restarts and workers; without a file (an app built in-process), only in
the memory of the process, until it stops.  A revoked id is kept until the
session would have ended anyway (:data:`LIFETIME`).

A banner (flash) is a second signed cookie, set with the redirect that
follows a save and holding the page it is for, its text and changeset: the page
shows it only if the address's ``?msg=`` and ``&cs=`` are exactly what the
server signed, so a link cannot make a page say anything.
"""

from __future__ import annotations

import base64
import contextlib
import fcntl
import hashlib
import hmac
import json
import os
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rpdstore.errors import TokenError

#: A session ends this long after the last page it was seen on ...
IDLE = 12 * 3600
#: ... and this long after login in any case.
LIFETIME = 7 * 24 * 3600
#: A live session's cookie is signed again (``seen`` moved) at most this often.
REFRESH = 300
#: A banner's cookie lives this long: the redirect it comes with is followed at once.
FLASH_LIFETIME = 60


def _b64(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).rstrip(b"=").decode("ascii")


def _unb64(text: str) -> bytes:
    return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))


class Signer:
    """Signed, tamper-evident JSON objects in cookie-safe text (``payload.signature``)."""

    def __init__(self, token: str, purpose: str) -> None:
        # One key per purpose, so that a banner can never pass for a session.
        self._key = hmac.new(token.encode("utf-8"), purpose.encode("ascii"), "sha256").digest()

    def mac(self, data: bytes) -> bytes:
        return hmac.new(self._key, data, "sha256").digest()

    def sign(self, value: dict[str, Any]) -> str:
        payload = _b64(json.dumps(value, separators=(",", ":")).encode("utf-8"))
        return payload + "." + _b64(self.mac(payload.encode("ascii")))

    def unsign(self, text: str | None) -> dict[str, Any] | None:
        """The object ``text`` holds, None if it is not one this signer signed."""
        if not text or len(text) > 4096 or not text.isascii():
            return None
        payload, _, signature = text.partition(".")
        try:
            given = _unb64(signature)
        except ValueError:
            return None
        if not hmac.compare_digest(given, self.mac(payload.encode("ascii"))):
            return None
        try:
            value = json.loads(_unb64(payload))
        except ValueError:
            return None
        return value if isinstance(value, dict) else None


@dataclass(frozen=True)
class Session:
    """A session as its cookie holds it."""

    id: str
    name: str
    issued: float
    seen: float

    def expired(self, now: float) -> bool:
        return now - self.seen > IDLE or now - self.issued > LIFETIME or now < self.issued - 60


class Revoked:
    """The ids of sessions logged out: in ``path`` (shared by processes) or in memory."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._ids: dict[str, float] = {}  # hashed session id -> when it would end anyway
        self._seen: tuple[int, int, int] | None = None  # the file's (inode, size, mtime)

    @staticmethod
    def _key(session_id: str) -> str:
        # The file holds hashes: a revoked id is dead, but needs not be readable either.
        return hashlib.sha256(session_id.encode("ascii")).hexdigest()[:32]

    def __contains__(self, session_id: str) -> bool:
        if self.path is not None:
            self._reload(self.path)
        return self._key(session_id) in self._ids

    def add(self, session_id: str, ends: float, now: float) -> None:
        self._ids = {k: t for k, t in self._ids.items() if t > now}
        self._ids[self._key(session_id)] = ends
        if self.path is not None:
            self._append(self.path, self._key(session_id), ends, now)

    def _reload(self, path: Path) -> None:
        try:
            info = path.stat()
        except FileNotFoundError:
            self._ids, self._seen = {}, None
            return
        except OSError as e:
            raise _unusable(path, "read", e) from None
        mark = (info.st_ino, info.st_size, info.st_mtime_ns)
        # A file changed within the file system's timestamp granularity may change
        # again with the same size and time: reread it until it has been still a while.
        if mark == self._seen and time.time() - info.st_mtime > 2:
            return
        try:
            with path.open("rb") as f:
                with contextlib.suppress(OSError):  # a file system without flock
                    fcntl.flock(f.fileno(), fcntl.LOCK_SH)
                self._ids = dict(_entries(f.read()))
        except OSError as e:
            raise _unusable(path, "read", e) from None
        self._seen = mark

    @staticmethod
    def _append(path: Path, key: str, ends: float, now: float) -> None:
        """Add ``key`` to the file, dropping the entries that ended, under an exclusive lock.

        The file is rewritten in place (not replaced), so a process waiting
        for the lock writes to the file the others read.
        """
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
        except OSError as e:
            raise _unusable(path, "write", e) from None
        with os.fdopen(fd, "r+b") as f:
            with contextlib.suppress(OSError):
                fcntl.flock(fd, fcntl.LOCK_EX)
            live = [(k, t) for k, t in _entries(f.read()) if t > now and k != key]
            live.append((key, ends))
            f.seek(0)
            f.truncate()
            f.write(b"".join(f"{k} {t:.0f}\n".encode("ascii") for k, t in live))
            f.flush()


def _unusable(path: Path, doing: str, e: OSError) -> TokenError:
    return TokenError(f"revoked sessions file {path}: cannot {doing} it: {e.strerror}")


def _entries(data: bytes) -> list[tuple[str, float]]:
    out = []
    for line in data.decode("ascii", "replace").splitlines():
        key, _, ends = line.partition(" ")
        with contextlib.suppress(ValueError):
            out.append((key, float(ends)))
    return out


@dataclass(frozen=True)
class Flash:
    """A banner: the page it is for (a path as in the address), its text, its changeset."""

    path: str
    message: str
    changeset: int | None


class Sessions:
    """Issue, check, refresh and revoke session cookies; sign and check banners."""

    def __init__(
        self,
        token: str,
        revoked: Path | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self._sessions = Signer(token, "rpdstore editor session v1")
        self._flashes = Signer(token, "rpdstore editor banner v1")
        self.revoked = Revoked(revoked)
        #: The time (seconds since the epoch); a test may move it.
        self.clock = clock

    def issue(self, name: str) -> str:
        now = self.clock()
        session = Session(secrets.token_urlsafe(16), name, now, now)
        return self.cookie(session)

    def cookie(self, s: Session) -> str:
        return self._sessions.sign({"id": s.id, "name": s.name, "iat": s.issued, "seen": s.seen})

    def read(self, cookie: str | None) -> Session | None:
        """The session ``cookie`` signs, expired or revoked or not (None: not one of ours)."""
        value = self._sessions.unsign(cookie)
        if value is None:
            return None
        sid, name, issued, seen = (value.get(k) for k in ("id", "name", "iat", "seen"))
        if not (
            isinstance(sid, str)
            and sid.isascii()
            and isinstance(name, str)
            and isinstance(issued, (int, float))
            and isinstance(seen, (int, float))
        ):
            return None
        return Session(sid, name, float(issued), float(seen))

    def live(self, cookie: str | None) -> Session | None:
        """The session ``cookie`` signs if it has neither ended nor been logged out."""
        s = self.read(cookie)
        if s is None or s.expired(self.clock()) or s.id in self.revoked:
            return None
        return s

    def refreshed(self, s: Session) -> str | None:
        """A new cookie for ``s`` seen now, if its last one is old enough to renew."""
        now = self.clock()
        return self.cookie(Session(s.id, s.name, s.issued, now)) if now - s.seen > REFRESH else None

    def csrf(self, s: Session) -> str:
        return _b64(self._sessions.mac(b"csrf\0" + s.id.encode("ascii")))

    def revoke(self, s: Session) -> None:
        self.revoked.add(s.id, s.issued + LIFETIME, self.clock())

    # -- banners ---------------------------------------------------------------------

    def flash(self, f: Flash) -> str:
        expires = self.clock() + FLASH_LIFETIME
        return self._flashes.sign({"p": f.path, "m": f.message, "c": f.changeset, "e": expires})

    def flash_of(self, cookie: str | None) -> Flash | None:
        value = self._flashes.unsign(cookie)
        if value is None:
            return None
        path, message, changeset, expires = (value.get(k) for k in ("p", "m", "c", "e"))
        if not (
            isinstance(path, str)
            and isinstance(message, str)
            and (changeset is None or isinstance(changeset, int))
            and isinstance(expires, (int, float))
            and expires >= self.clock()
        ):
            return None
        return Flash(path, message, changeset)
