#!/usr/bin/env python3
"""The pinned, hashed dependency locks, one per place the code runs, and the check that they match setup.cfg.

    .venv/bin/python tools/lock.py compile [TARGET ...]   # re-resolve (needs the index; uv, the [dev] extra)
    .venv/bin/python tools/lock.py check                  # offline: every lock matches what setup.cfg declares

Targets: robot-pc (install_requires alone), twin (+ [sim]), training (+ [train]); each lock is
requirements/<target>.txt, for `pip install --no-deps --require-hashes -r requirements/<target>.txt`. A lock is the
whole install: --no-deps, because the packages in requirements/lean-excludes.txt are left out on purpose (open3d
declares notebook and web-dashboard packages that nothing on the robot PC imports). Each lock's header carries the
digest of the requirements it was resolved from; `check` recomputes it from setup.cfg and also checks that every
declared requirement is pinned in the lock at a version it allows, so a dependency changed in setup.cfg without a
new lock fails with a line naming it.
"""
from __future__ import annotations

import argparse
import configparser
import hashlib
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from packaging.markers import default_environment
from packaging.requirements import InvalidRequirement, Requirement
from packaging.utils import canonicalize_name

REPO = Path(__file__).resolve().parents[1]
LOCK_DIR = REPO / "requirements"
EXCLUDES = LOCK_DIR / "lean-excludes.txt"
TARGETS = {"robot-pc": (), "twin": ("sim",), "training": ("train",)}
# The robot PC is Linux x86_64 (glibc >= 2.35: Ubuntu 22.04 and later) on the project's Python; the locks are
# resolved for it wherever they are made.
PYTHON_VERSION, PLATFORM = "3.11", "x86_64-manylinux_2_35"  # open3d-cpu 0.20 needs glibc 2.35
MARKER_ENV = {**default_environment(), "python_version": "3.11", "python_full_version": "3.11.7",
              "sys_platform": "linux", "platform_system": "Linux", "platform_machine": "x86_64",
              "os_name": "posix", "implementation_name": "cpython", "platform_python_implementation": "CPython"}
# The CPU build of torch (the [train] pin) is not on PyPI: it comes from the PyTorch CPU index, or a wheel folder.
TORCH_FIND_LINKS = os.environ.get("ECS_TORCH_FIND_LINKS", "/opt/wheels")
DIGEST_LINE = "# declared-sha256: "


class LockError(RuntimeError):
    """A lock that does not match setup.cfg, or one that cannot be made; the message names it."""


def _requirements(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if line.strip() and not line.strip().startswith("#")]


def declared(setup_cfg: Path, target: str) -> list[Requirement]:
    """The requirements a target installs, as setup.cfg declares them (markers kept)."""
    parser = configparser.ConfigParser(interpolation=None)
    parser.read(setup_cfg)
    lines = _requirements(parser.get("options", "install_requires"))
    for extra in TARGETS[target]:
        if not parser.has_option("options.extras_require", extra):
            raise LockError(f"{target}: setup.cfg has no [{extra}] extra")
        lines += _requirements(parser.get("options.extras_require", extra))
    try:
        return [Requirement(line) for line in lines]
    except InvalidRequirement as exc:
        raise LockError(f"{target}: setup.cfg: {exc}") from None


def declared_digest(requirements: list[Requirement]) -> str:
    return hashlib.sha256("\n".join(sorted(str(r) for r in requirements)).encode()).hexdigest()


def pins(lock_text: str) -> dict[str, str]:
    """name -> pinned version, from a requirements file of name==version lines."""
    found = {}
    for match in re.finditer(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(?:\[[^\]]*\])?==([^\s;\\]+)", lock_text, re.M):
        found[canonicalize_name(match.group(1))] = match.group(2)
    return found


def check_lock(setup_cfg: Path, lock_path: Path, target: str) -> list[str]:
    """What is wrong with one lock against setup.cfg; [] when it matches."""
    if not lock_path.exists():
        return [f"{target}: no lock at {lock_path.relative_to(REPO) if lock_path.is_relative_to(REPO) else lock_path}"
                f" (tools/lock.py compile {target})"]
    text = lock_path.read_text()
    requirements = declared(setup_cfg, target)
    problems = []
    recorded = next((line[len(DIGEST_LINE):].strip() for line in text.splitlines() if line.startswith(DIGEST_LINE)),
                    None)
    if recorded != declared_digest(requirements):
        problems.append(f"{target}: setup.cfg's requirements changed since the lock was made "
                        f"(tools/lock.py compile {target})")
    pinned = pins(text)
    for req in requirements:
        if req.marker is not None and not req.marker.evaluate(MARKER_ENV):
            continue  # another platform's alternative
        version = pinned.get(canonicalize_name(req.name))
        if version is None:
            problems.append(f"{target}: {req} is declared but not in the lock")
        elif not req.specifier.contains(version, prereleases=True):
            problems.append(f"{target}: {req} is declared but the lock pins {req.name}=={version}")
    if "--hash=sha256:" not in text:
        problems.append(f"{target}: the lock has no hashes")
    return problems


def compile_lock(target: str) -> Path:
    uv = shutil.which("uv") or str(Path(sys.executable).parent / "uv")
    if not Path(uv).exists():
        raise LockError("compile needs uv (the [dev] extra: pip install 'uv>=0.13,<0.14')")
    out = LOCK_DIR / f"{target}.txt"
    args = [uv, "pip", "compile", str(REPO / "setup.cfg"), "--generate-hashes", "--python-version", PYTHON_VERSION,
            "--python-platform", PLATFORM, "--excludes", str(EXCLUDES), "--no-emit-find-links", "--quiet",
            "--custom-compile-command", f"tools/lock.py compile {target}", "-o", str(out)]
    for extra in TARGETS[target]:
        args += ["--extra", extra]
    if "train" in TARGETS[target]:
        args += ["--find-links", TORCH_FIND_LINKS]
    # Not this machine's pip.conf (extra indexes, constraints): the lock is resolved from the public index alone
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PIP_", "UV_"))}
    proc = subprocess.run(args, capture_output=True, text=True, cwd=REPO, env=env)
    if proc.returncode != 0:
        raise LockError(f"{target}: uv pip compile failed: {proc.stderr.strip()[-800:]}")
    digest = declared_digest(declared(REPO / "setup.cfg", target))
    out.write_text(f"{DIGEST_LINE}{digest}\n" + out.read_text())
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=("compile", "check"))
    parser.add_argument("targets", nargs="*", default=list(TARGETS), metavar="TARGET")
    parser.add_argument("--setup-cfg", type=Path, default=REPO / "setup.cfg", help=argparse.SUPPRESS)
    parser.add_argument("--lock-dir", type=Path, default=LOCK_DIR, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    unknown = [t for t in args.targets if t not in TARGETS]
    if unknown:
        print(f"lock: unknown target {unknown[0]!r}: one of {', '.join(TARGETS)}", file=sys.stderr)
        return 2
    try:
        if args.command == "compile":
            for target in args.targets:
                path = compile_lock(target)
                print(f"lock: {target}: {len(pins(path.read_text()))} packages -> {path.relative_to(REPO)}")
            return 0
        problems = [p for t in args.targets for p in check_lock(args.setup_cfg, args.lock_dir / f"{t}.txt", t)]
    except LockError as exc:
        print(f"lock: {exc}", file=sys.stderr)
        return 2
    for problem in problems:
        print(f"lock: {problem}", file=sys.stderr)
    if not problems:
        print(f"lock: {', '.join(args.targets)}: match setup.cfg")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
