"""Bearer tokens and the operator's secret: how each is stored and checked.

Tokens the server makes (`new_token`: participant sessions, `coachlab researcher add`)
carry 256 random bits. The store keeps their SHA-256 (`hash_token`); a presented token
is hashed and looked up by that hash (an index on a hash of a 256-bit random secret
leaks nothing about the secret through timing), then the stored hash is checked again
with `hmac.compare_digest`. A slow or salted hash would add nothing for them: nobody can
enumerate 2**256 candidates, however fast the hash.

The operator's secret (`COACHLAB_RESEARCHER_TOKEN`) is chosen by a person, so it may be
guessable; a leaked database must not make guessing it cheap. It is stored salted and
slow (`hash_secret`: scrypt, a random 16-byte salt, the parameters beside the key) and
checked with `verify_secret`, which also accepts the unsalted SHA-256 rows that earlier
versions stored, so existing databases keep working (start-up rewrites the configured
secret's row; `server/bootstrap.py`). A salted hash cannot be looked up, so the request
path checks a presented secret against the scrypt rows once and then remembers the
match for a short while (`VerifiedSecrets`), keyed by the secret's SHA-256: scrypt runs
about once per secret per process per `ttl_s`, never on a participant's request.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import re
import secrets
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TypeVar

_SHA256 = re.compile(r"^[0-9a-f]{64}$")
T = TypeVar("T")

SCRYPT_PREFIX = "scrypt$"
SCRYPT_LOG2_N = 14
"""scrypt cost N = 2**14 with r=8, p=1 (16 MiB, ~50-100 ms here): the scrypt paper's
interactive-login parameters. The secret itself must already have 32+ characters."""
SCRYPT_R = 8
SCRYPT_P = 1
SALT_BYTES = 16
KEY_BYTES = 20
"""160-bit derived key: with the 16-byte salt and the parameters the stored string is
64 characters, the width of the existing `token_hash` column (no schema change)."""
TOKEN_HASH_MAX = 64


def new_token() -> str:
    """A fresh URL-safe token with 256 bits of randomness."""
    return secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    """What the store keeps for a generated token: hex SHA-256 (tokens are random, so no
    salt); also the lookup key of every token row."""
    return hashlib.sha256(token.encode()).hexdigest()


def token_matches(token: str, token_hash: str) -> bool:
    """Constant-time check of a presented token against a stored SHA-256 hash."""
    return hmac.compare_digest(hash_token(token), token_hash)


def _b64(raw: bytes) -> str:
    return base64.urlsafe_b64encode(raw).rstrip(b"=").decode()


def _unb64(text: str) -> bytes:
    return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))


def _scrypt(secret: str, salt: bytes, log2_n: int, r: int, p: int, dklen: int) -> bytes:
    n = 1 << log2_n
    return hashlib.scrypt(
        secret.encode(), salt=salt, n=n, r=r, p=p, dklen=dklen, maxmem=256 * r * n
    )


def hash_secret(secret: str) -> str:
    """A salted slow hash of an operator-chosen secret:
    `scrypt$<log2 N>$<r>$<p>$<salt>$<key>` (salt and key base64url, unpadded)."""
    salt = secrets.token_bytes(SALT_BYTES)
    key = _scrypt(secret, salt, SCRYPT_LOG2_N, SCRYPT_R, SCRYPT_P, KEY_BYTES)
    stored = f"{SCRYPT_PREFIX}{SCRYPT_LOG2_N}${SCRYPT_R}${SCRYPT_P}${_b64(salt)}${_b64(key)}"
    assert len(stored) <= TOKEN_HASH_MAX, "scrypt parameters outgrew the token_hash column"
    return stored


def is_salted(stored: str) -> bool:
    """Whether a stored hash is a `hash_secret` one (else: a legacy or generated SHA-256)."""
    return stored.startswith(SCRYPT_PREFIX)


def verify_secret(secret: str, stored: str) -> bool:
    """Whether `secret` is the one `stored` was made from: a `hash_secret` string (scrypt
    with its own salt and parameters) or a plain hex SHA-256 (generated tokens, and
    operator secrets stored by earlier versions). Constant-time comparison; a malformed
    stored value never matches."""
    if not is_salted(stored):
        return token_matches(secret, stored)
    try:
        log2_n, r, p, salt, key = stored[len(SCRYPT_PREFIX) :].split("$")
        expected = _unb64(key)
        got = _scrypt(secret, _unb64(salt), int(log2_n), int(r), int(p), len(expected))
    except (ValueError, OverflowError, binascii.Error, MemoryError):
        return False
    return hmac.compare_digest(got, expected)


class VerifiedSecrets:
    """Secrets that recently passed `verify_secret` against a salted row, remembered as
    {SHA-256 of the secret: the stored hash it matched} for `ttl_s` seconds.

    A hit gives the stored hash to look the row up by (an exact, indexed match), so a
    deleted row is refused at once and a row of another database (tests, several apps in
    one process) never matches by mistake. Only one slow check runs at a time in a
    process: a flood of wrong secrets costs at most one core, never the event loop that
    serves participants."""

    def __init__(self, ttl_s: float = 300.0, max_entries: int = 256) -> None:
        self.ttl_s = ttl_s
        self.max_entries = max_entries
        self._entries: dict[bytes, tuple[str, float]] = {}
        self._lock = threading.Lock()
        self._slow = threading.Lock()

    @staticmethod
    def _key(secret: str) -> bytes:
        return hashlib.sha256(secret.encode()).digest()

    def get(self, secret: str) -> str | None:
        key = self._key(secret)
        with self._lock:
            hit = self._entries.get(key)
            if hit is None:
                return None
            if hit[1] <= time.monotonic():
                del self._entries[key]
                return None
            return hit[0]

    def remember(self, secret: str, stored: str) -> None:
        now = time.monotonic()
        with self._lock:
            if len(self._entries) >= self.max_entries:
                for k in [k for k, (_, exp) in self._entries.items() if exp <= now]:
                    del self._entries[k]
                while len(self._entries) >= self.max_entries:
                    del self._entries[next(iter(self._entries))]  # oldest first
            self._entries[self._key(secret)] = (stored, now + self.ttl_s)

    def forget(self, secret: str) -> None:
        with self._lock:
            self._entries.pop(self._key(secret), None)

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()

    def _remembered(self, secret: str, by_hash: Callable[[str], T | None]) -> T | None:
        cached = self.get(secret)
        if cached is None:
            return None
        row = by_hash(cached)
        if row is None:
            self.forget(secret)
        return row

    def find(
        self,
        secret: str,
        by_hash: Callable[[str], T | None],
        salted_rows: Callable[[], Iterable[tuple[T, str]]],
    ) -> T | None:
        """The row `secret` belongs to, or None.

        `by_hash(h)`: the row whose stored hash is exactly `h` (an indexed lookup);
        `salted_rows()`: (row, stored hash) of every row with a salted hash, oldest
        first. Order: the SHA-256 lookup (generated tokens, legacy rows), then a
        remembered match, then scrypt against each salted row (remembered if found)."""
        row = by_hash(hash_token(secret))
        if row is not None:
            return row
        row = self._remembered(secret, by_hash)
        if row is not None:
            return row
        with self._slow:
            row = self._remembered(secret, by_hash)  # checked meanwhile by another thread
            if row is not None:
                return row
            for row, stored in salted_rows():
                if verify_secret(secret, stored):
                    self.remember(secret, stored)
                    return row
        return None


RESEARCHER_SECRETS = VerifiedSecrets()
"""The process's remembered operator secrets (filled by start-up and by requests)."""


def looks_like_token(token: str) -> bool:
    """Cheap shape check before any hashing or lookup (bounded length, URL-safe)."""
    return 8 <= len(token) <= 256 and token.isascii() and token.isprintable()


def new_id() -> str:
    """A random public id (hex, 128 bits)."""
    return secrets.token_hex(16)


def clip_path(root: Path, sha256: str) -> Path | None:
    """The clip file for a content address, or None if `sha256` is not 64 lowercase hex
    digits or the path would resolve outside `root` (a symlink, say): never escapes."""
    if not _SHA256.fullmatch(sha256):
        return None
    base = root.resolve()
    path = (base / f"{sha256}.mp4").resolve()
    return path if path.is_relative_to(base) and path.parent == base else None
