#!/usr/bin/env python3
"""The offline bundle (`make bundle`): everything a robot PC with no package index needs, in one folder.

    .venv/bin/python tools/bundle.py [--out dist/ecs-bundle] [--lock twin]

Writes OUT/ with wheels/ (every package of requirements/<lock>.txt, downloaded and checked against its hashes, and
the ecs wheel), requirements.txt (that lock), bin/firmware_bridge (the franka build: both backends) and lib/ (the
libfranka it links, when it is not the system's), goals/ (the shipped goals) and install.sh:

    OUT/install.sh /opt/ecs/venv        # a venv from the bundle alone (pip --no-index), the bridge in its bin/
    /opt/ecs/venv/bin/ecs-doctor
    /opt/ecs/venv/bin/ecs-runtime --goal OUT/goals/straight.json      # on the twin (the twin lock's bundle)

The default lock is the twin's (the robot PC's packages and mujoco), so the bundle also runs the twin; --lock
robot-pc leaves the twin out.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = REPO / ".venv" / "bin"
BRIDGE_BUILD = REPO / "build" / "firmware_bridge_franka"

INSTALL_SH = """#!/usr/bin/env bash
# Installs ecs from this bundle alone into the venv at $1 (default /opt/ecs/venv): no package index is used.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="${1:-/opt/ecs/venv}"
python="${PYTHON:-python3.11}"
"$python" -m venv "$venv"
export PIP_NO_INDEX=1 PIP_CONFIG_FILE=/dev/null PIP_DISABLE_PIP_VERSION_CHECK=1
"$venv/bin/pip" install --quiet --no-deps --require-hashes --find-links "$here/wheels" -r "$here/requirements.txt"
"$venv/bin/pip" install --quiet --no-deps "$here"/wheels/ecs-*.whl
install -m 755 "$here/bin/firmware_bridge" "$venv/bin/firmware_bridge"
if [ -d "$here/lib" ]; then mkdir -p "$venv/lib" && cp -a "$here"/lib/* "$venv/lib/"; fi
echo "ecs installed in $venv; check it with $venv/bin/ecs-doctor"
"""


def run(args, **kw) -> None:
    proc = subprocess.run(args, capture_output=True, text=True, **kw)
    if proc.returncode != 0:
        raise SystemExit(f"bundle: {' '.join(map(str, args[:4]))} ... failed:\n{(proc.stderr or proc.stdout)[-1500:]}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=REPO / "dist" / "ecs-bundle")
    parser.add_argument("--lock", default="twin", choices=("robot-pc", "twin"))
    args = parser.parse_args(argv)
    lock = REPO / "requirements" / f"{args.lock}.txt"
    bridge = BRIDGE_BUILD / "firmware_bridge"
    if not bridge.exists():
        print(f"bundle: no franka bridge at {bridge}: run make setup (or make franka) first", file=sys.stderr)
        return 2
    out = args.out
    if out.exists():
        shutil.rmtree(out)
    wheels = out / "wheels"
    wheels.mkdir(parents=True)
    print(f"bundle: {lock.relative_to(REPO)} -> {wheels} (pip download, hashes checked)", flush=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PIP_")}  # the public index, not this host's
    run([str(BIN / "pip"), "download", "--quiet", "--no-deps", "--require-hashes", "--only-binary=:all:",
         "--isolated", "-d", str(wheels), "-r", str(lock)], env=env)
    run([str(BIN / "pip"), "wheel", "--quiet", "--no-deps", "-w", str(wheels), str(REPO)])
    shutil.copy(lock, out / "requirements.txt")
    # The installed bridge: its RUNPATH names the venv's liblcm and lib/ beside it ($ORIGIN, CMakeLists.txt).
    stage = out / ".stage"
    run(["cmake", "--install", str(BRIDGE_BUILD), "--prefix", str(stage)])
    (out / "bin").mkdir()
    shutil.copy2(stage / "bin" / "firmware_bridge", out / "bin" / "firmware_bridge")
    shutil.rmtree(stage)
    vendored = REPO / "build" / "libfranka" / "lib"
    if vendored.is_dir():
        (out / "lib").mkdir()
        for so in vendored.glob("libfranka.so*"):
            shutil.copy2(so, out / "lib" / so.name, follow_symlinks=False)
    shutil.copytree(REPO / "goals", out / "goals")
    (out / "install.sh").write_text(INSTALL_SH)
    (out / "install.sh").chmod(0o755)
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file() and not p.is_symlink()) / 1e6
    count = len(list(wheels.glob("*.whl")))
    print(f"bundle: {out} ({count} wheels, {size:.0f} MB); install with {out / 'install.sh'} VENV")
    return 0


if __name__ == "__main__":
    sys.exit(main())
