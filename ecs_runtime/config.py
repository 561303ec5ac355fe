"""One config loader for every ecs process.

A config is a tree of frozen dataclasses, filled from a TOML file and `--set section.key=value` overrides. Unknown
keys, missing keys and values of the wrong type are errors that name the key. A file may start with
`extends = "other.toml"` (relative to itself) to take every value from another file and change a few.

    cfg = load_config(EcsConfig, path, ["lcm.url=memq://"])
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tomllib
import types
import typing
from importlib import resources
from pathlib import Path
from typing import Any, Literal, Sequence, TypeVar

from ecs_runtime.bus import BusError, check_url

T = TypeVar("T")

DEFAULT_CONFIG_NAME = "twin.toml"


class ConfigError(ValueError):
    """A config file or override is wrong; the message names the key."""


# --------------------------------------------------------------------------------------------------------------------
# The schema. Each process reads its own section; later issues add sections here, one place for all of them.


@dataclasses.dataclass(frozen=True)
class LcmConfig:
    url: str

    def __post_init__(self):
        try:
            check_url(self.url)
        except BusError as exc:
            raise ConfigError(f"lcm.url: {exc}") from None


@dataclasses.dataclass(frozen=True)
class HeartbeatConfig:
    rate_hz: float

    def __post_init__(self):
        if not self.rate_hz > 0:
            raise ConfigError(f"heartbeat.rate_hz: must be > 0, got {self.rate_hz}")


@dataclasses.dataclass(frozen=True)
class EcsConfig:
    # "twin": the MuJoCo cell stands in for the hardware; "hardware": a real Panda, NetFT and camera.
    target: Literal["twin", "hardware"]
    lcm: LcmConfig
    heartbeat: HeartbeatConfig


# --------------------------------------------------------------------------------------------------------------------
# Loading.


def default_config_path() -> Path:
    return Path(str(resources.files("ecs_runtime") / "configs" / DEFAULT_CONFIG_NAME))


def read_toml(path: Path, _seen: tuple[Path, ...] = ()) -> dict:
    """Reads a TOML file and resolves its `extends` chain."""
    path = Path(path).resolve()
    if path in _seen:
        raise ConfigError(f"config {path}: `extends` loops back to itself")
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config {path}: not valid TOML: {exc}") from None
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"config {path}: `extends` must be a file name")
    return merge(read_toml(path.parent / base, _seen + (path,)), data)


def merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for key, value in top.items():
        out[key] = merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def parse_override(text: str) -> tuple[list[str], Any, str]:
    """'a.b=1.5' -> (['a', 'b'], 1.5, raw). Values are TOML ('true', '2', '[1, 2]', '"s"'); bare words are strings."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {text!r}: expected key=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.split("."), value, raw


def apply_override(data: dict, path: list[str], value: Any) -> None:
    node = data
    for part in path[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{'.'.join(path)}: {part!r} is a value, not a section")
        node = child
    node[path[-1]] = value


def load_config(cls: type[T], path: Path | None = None, overrides: Sequence[str] = ()) -> T:
    data = read_toml(path or default_config_path())
    for text in overrides:
        key_path, value, _ = parse_override(text)
        apply_override(data, key_path, value)
    return build(cls, data, "")


def build(cls: type[T], data: Any, prefix: str) -> T:
    """Builds dataclass `cls` from nested dicts, checking every key and type."""
    where = prefix.rstrip(".") or "config"
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a section (table), got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"unknown key '{prefix}{unknown[0]}'")
    values = {}
    for name, field in fields.items():
        key = prefix + name
        if name not in data:
            if field.default is not dataclasses.MISSING:
                continue
            if field.default_factory is not dataclasses.MISSING:
                continue
            raise ConfigError(f"missing key '{key}'")
        values[name] = convert(hints[name], data[name], key)
    try:
        return cls(**values)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def convert(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, key + ".")
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(f"bad value for '{key}': {value!r}, expected one of {', '.join(map(repr, choices))}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None or (isinstance(value, str) and value.lower() == "none"):
            if type(None) in args:
                return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return convert(arg, value, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"bad value for '{key}': {value!r}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"bad value for '{key}': {value!r}, expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"bad value for '{key}': expected {len(args)} items, got {len(value)}")
        return tuple(convert(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"bad value for '{key}': {value!r}, expected true or false")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"bad value for '{key}': {value!r}, expected an integer")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
            return float(value)
        raise ConfigError(f"bad value for '{key}': {value!r}, expected a finite number")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"bad value for '{key}': {value!r}, expected a string")
    raise ConfigError(f"'{key}': unsupported config type {tp!r}")  # a schema bug, caught by test_config


# --------------------------------------------------------------------------------------------------------------------
# Command-line glue shared by every process.


def add_config_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=None,
                        help=f"TOML config file (default: the packaged {DEFAULT_CONFIG_NAME}, which targets the twin)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override one config value, e.g. --set lcm.url=memq:// (repeatable)")


def config_from_args(args: argparse.Namespace, cls: type[T] = EcsConfig, prog: str = "ecs") -> T:
    """Loads the config named by --config/--set; on error prints one line naming the key and exits 2."""
    try:
        return load_config(cls, args.config, args.overrides)
    except ConfigError as exc:
        print(f"{prog}: config error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
