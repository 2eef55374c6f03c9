"""The client's memory of GET answers: each with its ``ETag``, the least recently used dropped.

The transport (:mod:`rpdstore.client.transport`) sends a remembered answer's ETag
as ``If-None-Match``; a 304 reuses the answer parsed before, so a robot reading
its settings again costs no JSON.  An answer without an ETag is not kept.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from threading import Lock
from typing import Any

__all__ = ["Answer", "AnswerCache"]


@dataclass(frozen=True, slots=True)
class Answer:
    """A remembered answer: its ETag, status, and parsed body (an error's message)."""

    etag: str
    status: int
    value: Any


class AnswerCache:
    """The last ``size`` answers by URL, least recently used dropped first."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._answers: OrderedDict[str, Answer] = OrderedDict()
        self._lock = Lock()

    def get(self, url: str) -> Answer | None:
        with self._lock:
            found = self._answers.get(url)
            if found is not None:
                self._answers.move_to_end(url)
            return found

    def put(self, url: str, answer: Answer | None) -> None:
        with self._lock:
            if answer is None or self.size <= 0:
                self._answers.pop(url, None)
                return
            self._answers[url] = answer
            self._answers.move_to_end(url)
            while len(self._answers) > self.size:
                self._answers.popitem(last=False)

    def __len__(self) -> int:
        return len(self._answers)
