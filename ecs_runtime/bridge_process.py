"""ecs-bridge: firmware_bridge, configured by the one config loader.

    ecs-bridge [--config FILE] [--set bridge.guard.max_force_n=20 ...] [--print-flags]

Loads and checks the config as every ecs process does (an error is one line naming the key, exit 2), then becomes
the C++ bridge (exec: the same process, the same pid), handing it [lcm] url, [bridge] and [cell.arm] as flags named
by their keys (--bridge.guard.max_force_n=30). The bridge parses no config file of its own, so what it enforces is
what this loader checked. --print-flags prints the flags, one per line, instead.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import sys
from pathlib import Path

from ecs_runtime.config import EcsConfig, add_config_args, config_fingerprint, config_from_args

PROCESS = "firmware_bridge"
BRIDGE_BIN_ENV = "ECS_BRIDGE_BIN"
# Where `make setup` builds it when this package runs from a checkout (an editable install), per backend: the twin's
# build, and the build against libfranka.
CHECKOUT_BUILDS = {backend: Path(__file__).resolve().parents[1] / "build" / folder / "firmware_bridge"
                   for backend, folder in (("twin", "firmware_bridge"), ("franka", "firmware_bridge_franka"))}


class BridgeNotFound(RuntimeError):
    pass


def bridge_binary(backend: str = "twin") -> Path:
    """The bridge this process starts, first found of: $ECS_BRIDGE_BIN; the checkout's build for the backend;
    `firmware_bridge` beside this Python (a venv the offline bundle installed, tools/bundle.py); `firmware_bridge`
    on PATH (`cmake --install build/firmware_bridge_franka` on a robot PC puts it in /usr/local/bin; the franka
    build runs the twin backend as well)."""
    if BRIDGE_BIN_ENV in os.environ:
        path = Path(os.environ[BRIDGE_BIN_ENV])
        if not path.is_file():
            raise BridgeNotFound(f"firmware_bridge not found at {path} (${BRIDGE_BIN_ENV})")
        return path
    build = CHECKOUT_BUILDS[backend]
    if build.is_file():
        return build
    beside = Path(sys.executable).parent / "firmware_bridge"
    if beside.is_file():
        return beside
    on_path = shutil.which("firmware_bridge")
    if on_path:
        return Path(on_path)
    raise BridgeNotFound(f"firmware_bridge not found: not at ${BRIDGE_BIN_ENV}, {build} or on PATH "
                         f"(run `make setup` in a checkout, or install the bridge)")


def _value(value) -> str:
    if isinstance(value, tuple):
        return ",".join(_value(v) for v in value)
    if isinstance(value, float):
        return repr(value)  # the shortest text that reads back as the same double
    return str(value)


def _section_flags(prefix: str, section) -> list[str]:
    flags = []
    for field in dataclasses.fields(section):
        value, key = getattr(section, field.name), f"{prefix}.{field.name}"
        if value is None:  # an optional key left unset is a flag not given
            continue
        flags += _section_flags(key, value) if dataclasses.is_dataclass(value) else [f"--{key}={_value(value)}"]
    return flags


def bridge_flags(config: EcsConfig, fingerprint: str) -> list[str]:
    """Every setting the bridge reads, as --key=value flags (firmware_bridge/src/config.cpp reads each one)."""
    return ([f"--lcm.url={config.lcm.url}", f"--fingerprint={fingerprint}"] + _section_flags("bridge", config.bridge)
            + _section_flags("cell.arm", config.cell.arm))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="ecs-bridge", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(parser)
    parser.add_argument("--print-flags", action="store_true", help="print the bridge's flags and exit")
    args = parser.parse_args(argv)
    config = config_from_args(args, EcsConfig, PROCESS)
    flags = bridge_flags(config, config_fingerprint(args.config, args.overrides))
    if args.print_flags:
        print("\n".join(flags))
        return 0
    try:
        binary = bridge_binary(config.bridge.backend)
    except BridgeNotFound as exc:
        print(f"{PROCESS}: {exc}", file=sys.stderr)
        return 1
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(binary, [PROCESS, *flags])


if __name__ == "__main__":
    sys.exit(main())
