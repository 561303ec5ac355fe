"""Who may command the arm: the holder of a key, never just anyone on the bus.

LCM is an unauthenticated multicast bus: any process on this host (TTL 0 keeps it on the host) can publish on any
channel, and the session id the bridge reports in ECS_ROBOT_STATE is no secret. So every ee_target_t and
bridge_request_t carries `mac`, an HMAC-SHA256 of its own LCM encoding (with `mac` all zero) under a key read from
`bridge.auth_key_file` (at least 32 random bytes, hex, a file only its owner may read). The bridge drops anything
else (firmware_bridge/src/auth.cpp). On the twin the launcher makes a key per stack; on hardware it is made at
install (`python -m ecs_runtime.auth PATH`).

What the MAC stops: a process that cannot read the key file (another user, a sandbox, a tool on a log), a replayed
log (its messages are stale and out of sequence, and a new stack's key differs), another stack's client. What it
does not stop: a process of the same user that reads the key file, or root.
"""
from __future__ import annotations

import argparse
import hashlib
import hmac
import os
import secrets
import stat
import struct
import sys
from pathlib import Path

from ecs_runtime.files import InputFileError, read_text

KEY_BYTES = 32
MAC_BYTES = 32


class AuthError(ValueError):
    """The key file is unusable; the message names it and says why."""


def write_key_file(path) -> Path:
    """A new random key at path, readable by its owner only (the file must not exist)."""
    path = Path(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(KEY_BYTES) + "\n")
    return path


def read_key(path) -> bytes:
    path = Path(path)
    try:
        info = path.stat()
    except OSError:
        raise AuthError(f"arm key {path}: file not found (bridge.auth_key_file; make one with "
                        f"`python -m ecs_runtime.auth {path}`)") from None
    if info.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise AuthError(f"arm key {path}: readable by others (mode {stat.S_IMODE(info.st_mode):o}); "
                        f"chmod 600 {path}")
    try:
        key = bytes.fromhex(read_text(path, "arm key", max_bytes=4096).strip())
    except InputFileError as exc:
        raise AuthError(str(exc)) from None
    except ValueError:
        raise AuthError(f"arm key {path}: not hex") from None
    if len(key) < KEY_BYTES:
        raise AuthError(f"arm key {path}: {len(key)} bytes, at least {KEY_BYTES} needed")
    return key


def mac_of(msg, key: bytes) -> list[int]:
    """The mac field's value for msg (as lcm-gen's int8_t array: signed bytes)."""
    saved = list(msg.mac)
    msg.mac = [0] * MAC_BYTES
    try:
        digest = hmac.new(key, msg.encode(), hashlib.sha256).digest()
    finally:
        msg.mac = saved
    return list(struct.unpack(f"{MAC_BYTES}b", digest))


def sign(msg, key: bytes):
    msg.mac = mac_of(msg, key)
    return msg


def verify(msg, key: bytes) -> bool:
    return hmac.compare_digest(struct.pack(f"{MAC_BYTES}b", *msg.mac), struct.pack(f"{MAC_BYTES}b", *mac_of(msg, key)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ecs_runtime.auth",
                                     description="Makes the key that lets a client command the arm (mode 600).")
    parser.add_argument("path", type=Path)
    args = parser.parse_args(argv)
    try:
        write_key_file(args.path)
    except FileExistsError:
        print(f"{args.path}: exists; remove it first to make a new key (clients must then read the new one)",
              file=sys.stderr)
        return 1
    print(f"wrote {args.path}; set bridge.auth_key_file = \"{args.path}\"")
    return 0


if __name__ == "__main__":
    sys.exit(main())
