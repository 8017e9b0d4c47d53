"""Random bearer tokens, stored only as SHA-256 hashes (compared by lookup on the hash)."""

from __future__ import annotations

import hashlib
import hmac
import secrets


def new_token() -> str:
    """A fresh URL-safe token with 256 bits of randomness."""
    return secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    """What the store keeps: hex SHA-256 of the token (tokens are random, so no salt)."""
    return hashlib.sha256(token.encode()).hexdigest()


def token_matches(token: str, token_hash: str) -> bool:
    """Constant-time check of a presented token against a stored hash."""
    return hmac.compare_digest(hash_token(token), token_hash)


def new_id() -> str:
    """A random public id (hex, 128 bits)."""
    return secrets.token_hex(16)
