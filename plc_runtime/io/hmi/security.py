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


class AuditLog:
    """One JSON line per write or command: when, who, through what, what, outcome, why.

    Goes to a file (``audit_log``) and to the ``plc_runtime.hmi.audit`` logger.
    """

    def __init__(self, path: str | os.PathLike[str] | None) -> None:
        self.path = Path(path) if path else None
        self.log = logging.getLogger("plc_runtime.hmi.audit")
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)

    def record(self, *, user: str, via: str, target: str, value: Any, outcome: str,
               reason: str = "", request: int | None = None) -> dict[str, Any]:
        entry = {"time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime()) + "Z",
                 "user": user, "via": via, "target": target, "value": value,
                 "outcome": outcome, "reason": reason, "request": request}
        line = json.dumps(entry, default=str)
        self.log.info("%s", line)
        if self.path is not None:
            with open(self.path, "a", encoding="utf-8") as f:
                f.write(line + "\n")
        return entry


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
           "UserDirectory", "new_token", "same_secret", "AuditLog", "main"]
