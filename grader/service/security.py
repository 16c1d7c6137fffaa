"""Bearer tokens: the instructor's (from settings) and one per student, stored as a SHA-256 hash.

Student tokens are 256 random bits (`secrets.token_urlsafe(32)`), so a plain SHA-256 is enough to make a
leaked database useless for logging in (nothing to brute-force, unlike a password) and lets a token be looked
up by its hash through an index.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass
from typing import Literal


def new_token() -> str:
    """256 random bits, URL-safe; never starting with '-' (a spreadsheet reads a cell starting with it as a
    formula, and the tokens CSV of a roster import must show the token as it is). Costs 1/64 of a bit."""
    while True:
        token = secrets.token_urlsafe(32)
        if not token.startswith("-"):
            return token


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).hexdigest()


def same_token(given: str, expected: str) -> bool:
    return hmac.compare_digest(given.encode("utf-8", "surrogatepass"), expected.encode("utf-8"))


@dataclass(frozen=True)
class Principal:
    """Who is asking: the instructor (sees everything) or one student (sees their own submissions)."""

    role: Literal["instructor", "student"]
    student_id: int | None = None
    name: str | None = None
    active: bool = True  # a deactivated student may read their submissions, not submit

    @property
    def is_instructor(self) -> bool:
        return self.role == "instructor"
