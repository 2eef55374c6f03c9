"""Who may write: a bearer token for the API, a session plus form token for the editor.

``rpdstore serve`` keeps one secret token in a file only its owner can read
(0600; created on first use, reused after, so clients keep working across
restarts).  API writes send it as ``Authorization: Bearer TOKEN``; it is
compared in constant time.  The editor logs in once with the token and a name
(the link ``serve`` prints, or a form) and gets a signed session cookie that is
``HttpOnly`` and ``SameSite=Strict``; each session has its own CSRF token that
every form carries.  Sessions are kept by nobody but the browser
(``rpdstore.server.sessions``): a restart or another worker process keeps
them; a new token ends them all.
"""

from __future__ import annotations

import hmac
import os
import secrets
import stat
from pathlib import Path

from rpdstore.errors import TokenError
from rpdstore.server.sessions import Sessions

#: Where the token lives unless ``--token-file`` says otherwise.
TOKEN_ENV = "RPDSTORE_TOKEN_FILE"
COOKIE = "rpdstore_session"
#: The cookie of the banner the next page shows.
FLASH_COOKIE = "rpdstore_flash"


def default_token_file() -> Path:
    """``$RPDSTORE_TOKEN_FILE``, else ``$XDG_CONFIG_HOME/rpdstore/token`` (~/.config)."""
    env = os.environ.get(TOKEN_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "rpdstore" / "token"


def revoked_file(token_file: Path) -> Path:
    """Where the sessions logged out with ``token_file``'s token are listed: beside it."""
    return token_file.with_name(token_file.name + ".revoked")


def load_or_create_token(path: Path) -> tuple[str, bool]:
    """The token in ``path`` (created, 0600, if missing); True if it was just created.

    A token file that others may read is refused, as ssh refuses such keys.
    """
    try:
        info = path.stat()
    except FileNotFoundError:
        token = secrets.token_urlsafe(32)
        try:
            path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except OSError as e:
            raise TokenError(f"token file {path}: cannot create it: {e.strerror}") from None
        with os.fdopen(fd, "w") as f:
            f.write(token + "\n")
        return token, True
    except OSError as e:
        raise TokenError(f"token file {path}: cannot read it: {e.strerror}") from None
    if not stat.S_ISREG(info.st_mode):
        raise TokenError(f"token file {path}: not a regular file")
    if info.st_mode & 0o077:
        raise TokenError(
            f"token file {path}: others may read it (mode {stat.S_IMODE(info.st_mode):o}); "
            f"run 'chmod 600 {path}'"
        )
    try:
        token = path.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as e:
        raise TokenError(f"token file {path}: cannot read it: {e}") from None
    if len(token) < 16:
        raise TokenError(f"token file {path}: the token is shorter than 16 characters")
    return token, False


def same(a: str, b: str) -> bool:
    """Constant-time comparison of two secrets."""
    return hmac.compare_digest(a.encode("utf-8"), b.encode("utf-8"))


class Auth:
    """The server's token: API bearer checks, and the editor's sessions signed with it."""

    def __init__(self, token: str, *, revoked: Path | None = None) -> None:
        self.token = token
        #: ``revoked``: the file listing logged-out sessions (None: in memory only).
        self.sessions = Sessions(token, revoked)

    def bearer(self, header: str | None) -> bool:
        """Whether an ``Authorization`` header carries the token."""
        if not header:
            return False
        scheme, _, credential = header.partition(" ")
        return scheme.lower() == "bearer" and same(credential.strip(), self.token)

    def login(self, token: str, name: str) -> str | None:
        """A new session's cookie for the right token, else None."""
        if not same(token.strip(), self.token):
            return None
        return self.sessions.issue(name)
