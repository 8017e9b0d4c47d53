"""Random bearer tokens, stored only as SHA-256 hashes.

A presented token is hashed and looked up by its hash (an index on a hash of a
256-bit random secret leaks nothing about the secret through timing), then the
stored hash is checked again with `hmac.compare_digest`.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
from pathlib import Path

_SHA256 = re.compile(r"^[0-9a-f]{64}$")


def new_token() -> str:
    """A fresh URL-safe token with 256 bits of randomness."""
    return secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    """What the store keeps: hex SHA-256 of the token (tokens are random, so no salt)."""
    return hashlib.sha256(token.encode()).hexdigest()


def token_matches(token: str, token_hash: str) -> bool:
    """Constant-time check of a presented token against a stored hash."""
    return hmac.compare_digest(hash_token(token), token_hash)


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
