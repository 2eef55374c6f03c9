"""The visual RPD editor at ``/``: server-rendered pages that work with plain forms.

Pages: the fleet (filter, counts by model and device type, add a robot), a
robot (parameters, settings by module and alias, a top view with its
devices, add a sensor, copy/rename/remove, its history with revert), a
changeset, and the login.  Every change goes through a preview of its diff
first, then saves as one changeset guarded by the robot's revision: an
editor whose robot was saved meanwhile by somebody else gets a conflict
banner with their change and keeps everything typed.  Reverting and removing
(``confirm.py``) go through a page showing exactly what will go, then confirm.
A small script (``static/editor.js``) moves the device preview while a sensor
form is filled in (without it the Preview button draws the same) and saves the
focused form on Ctrl+S or Ctrl+Enter.

Every POST passes :meth:`Editor.guard`: a same-origin request (``Sec-Fetch-Site``
and ``Origin``), a live session (cookie ``SameSite=Strict``, ``HttpOnly``)
and the session's form token.  Pages carry a Content-Security-Policy that
allows nothing from elsewhere.
"""

from __future__ import annotations

from fastapi import FastAPI

from rpdstore.server.auth import Auth
from rpdstore.server.editor import (
    changesets,
    confirm,
    fleet,
    fleet_history,
    profiles,
    robot,
    session,
)
from rpdstore.server.editor.pages import Editor
from rpdstore.store import Store

__all__ = ["add_editor_routes"]


def add_editor_routes(app: FastAPI, store: Store, auth: Auth | None) -> None:
    """The editor's pages and forms on ``app``."""
    ed = Editor(store, auth)
    # confirm and profiles before robot: their GET /robots/{robot}/remove and /reset
    # pages would otherwise be taken by the robot page's /robots/{robot:rpath}
    for routes in (session, fleet, confirm, profiles, robot, changesets, fleet_history):
        routes.add_routes(app, ed)
