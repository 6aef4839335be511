"""Users, passwords, tokens and the audit log of the operator servers.

Passwords are never in the configuration in clear: a user has ``password_env`` (the name of
an environment variable that holds it, read in the server process) or ``password_hash``
(``pbkdf2_sha256$ITERATIONS$SALT_HEX$HASH_HEX``, made with ``python -m
plc_runtime.io.hmi.security``).  Roles: ``operator`` (read, write, commands) and ``viewer``
(read only).  Comparisons are constant-time.
"""

from __future__ import annotations

import getpass
import hashlib
import hmac
import json
import logging
import math
import os
import secrets
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

OPERATOR, VIEWER = "operator", "viewer"
ROLES = (OPERATOR, VIEWER)
_ITERATIONS = 200_000


def hash_password(password: str, *, iterations: int = _ITERATIONS,
                  salt: bytes | None = None) -> str:
    """The ``password_hash`` form of ``password`` (PBKDF2-HMAC-SHA256, random salt)."""
    salt = salt if salt is not None else secrets.token_bytes(16)
    digest = hashlib.pbkdf2_hmac("sha256", password.encode(), salt, iterations)
    return f"pbkdf2_sha256${iterations}${salt.hex()}${digest.hex()}"


def verify_password(password: str, encoded: str) -> bool:
    """True if ``password`` matches ``encoded`` (a :func:`hash_password` string)."""
    try:
        scheme, iterations, salt_hex, digest_hex = encoded.split("$")
        if scheme != "pbkdf2_sha256":
            return False
        digest = hashlib.pbkdf2_hmac("sha256", password.encode(), bytes.fromhex(salt_hex),
                                     int(iterations))
    except (ValueError, TypeError):
        return False
    return hmac.compare_digest(digest.hex(), digest_hex)


@dataclass(frozen=True)
class UserEntry:
    name: str
    role: str
    password_hash: str | None = None
    password_env: str | None = None


class UserDirectory:
    """Checks a user name and password; the result is the user's role or None."""

    def __init__(self, users: list[UserEntry]) -> None:
        self._users = {u.name: u for u in users}
        # one hash per password_env user, made at start: the environment is read once
        self._hashes: dict[str, str] = {}
        for u in users:
            if u.password_hash:
                self._hashes[u.name] = u.password_hash
            elif u.password_env:
                secret = os.environ.get(u.password_env)
                if secret:
                    self._hashes[u.name] = hash_password(secret, iterations=20_000)
        self._dummy = hash_password(secrets.token_hex(8), iterations=20_000)

    def authenticate(self, name: str | None, password: str | None) -> str | None:
        if not name or password is None:
            return None
        encoded = self._hashes.get(name)
        # verify against a dummy for an unknown user: the same work, no user enumeration
        ok = verify_password(password, encoded or self._dummy)
        if not ok or encoded is None:
            return None
        return self._users[name].role

    def missing_secrets(self) -> list[str]:
        """Users whose password_env variable is unset (they cannot log in)."""
        return [n for n, u in self._users.items() if n not in self._hashes and u.password_env]


def new_token() -> str:
    """A random access token (URL-safe, 192 bits)."""
    return secrets.token_urlsafe(24)


def same_secret(a: str | None, b: str | None) -> bool:
    return a is not None and b is not None and hmac.compare_digest(a.encode(), b.encode())


def audit_value(value: Any, depth: int = 0) -> Any:
    """``value`` as strict JSON: a non-finite float as its text (``"nan"``, ``"inf"``,
    ``"-inf"``), bytes and other objects as their repr, long texts and deep structures cut
    (what an operator sent is recorded, never more than a few hundred characters of it)."""
    if value is None or isinstance(value, (bool, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    if isinstance(value, str):
        return value if len(value) <= 200 else value[:197] + "..."
    if depth < 2 and isinstance(value, (list, tuple)):
        return [audit_value(v, depth + 1) for v in value[:16]]
    if depth < 2 and isinstance(value, dict):
        return {str(k)[:60]: audit_value(v, depth + 1) for k, v in list(value.items())[:16]}
    return audit_value(repr(value), depth + 1)


class AuditLog:
    """One strict-JSON line per attempt, accepted or refused: when, who, through what
    (``web``, ``opcua``), what, the value, the outcome, why, and the kind of refusal.

    Goes to a file (``audit_log``; mode 0600, like the run's result: it names users) and to
    the ``plc_runtime.hmi.audit`` logger.  The file is rotated by size: past ``max_bytes``
    it becomes ``NAME.1`` (``NAME.1`` becomes ``NAME.2``, ..., ``backups`` files are kept).
    """

    def __init__(self, path: str | os.PathLike[str] | None, *, max_bytes: int = 10_000_000,
                 backups: int = 5) -> None:
        self.path = Path(path) if path else None
        self.max_bytes, self.backups = max_bytes, backups
        self.log = logging.getLogger("plc_runtime.hmi.audit")
        self.lines = 0
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)

    def record(self, *, user: str, via: str, target: str, value: Any, outcome: str,
               reason: str = "", request: int | None = None,
               kind: str = "") -> dict[str, Any]:
        now = time.time()
        entry = {"time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(now))
                 + f".{int(now % 1 * 1000):03d}Z",
                 "user": str(user), "via": via, "target": str(target),
                 "value": audit_value(value), "outcome": outcome, "reason": str(reason),
                 "kind": kind, "request": request}
        line = json.dumps(entry, allow_nan=False, ensure_ascii=False)
        self.log.info("%s", line)
        if self.path is not None:
            self._append(line.encode() + b"\n")
        self.lines += 1
        return entry

    def _append(self, data: bytes) -> None:
        assert self.path is not None
        try:
            if self.path.stat().st_size + len(data) > self.max_bytes:
                self._rotate()
        except FileNotFoundError:
            pass
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
        try:
            os.fchmod(fd, 0o600)  # also a file that existed with a wider mode
            os.write(fd, data)
        finally:
            os.close(fd)

    def _rotate(self) -> None:
        assert self.path is not None
        for k in range(self.backups - 1, 0, -1):
            older = self.path.with_name(f"{self.path.name}.{k}")
            if older.exists():
                os.replace(older, self.path.with_name(f"{self.path.name}.{k + 1}"))
        os.replace(self.path, self.path.with_name(f"{self.path.name}.1"))


def main(argv: list[str] | None = None) -> int:
    """``python -m plc_runtime.io.hmi.security``: print a password_hash for the config."""
    del argv
    pw = getpass.getpass("password: ") if sys.stdin.isatty() else sys.stdin.readline().rstrip("\n")
    if not pw:
        print("error: empty password", file=sys.stderr)
        return 2
    print(hash_password(pw))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["OPERATOR", "VIEWER", "ROLES", "hash_password", "verify_password", "UserEntry",
           "UserDirectory", "new_token", "same_secret", "audit_value", "AuditLog", "main"]
