#!/usr/bin/env python3
"""A screenshot of ecs-view's native viewer for a run, headless: Xvfb and Mesa's software Vulkan (apt: xvfb
mesa-vulkan-drivers xdotool), the viewer's own --screenshot-to.

    .venv/bin/python tools/view_screenshot.py RUN_DIR [--out docs/view.png] [--size 1600x1000]

The recording is made as ecs-view --log makes it, with the time panel set to play through fast, so the picture
shows the run at its end (a viewer opening a recording starts at its beginning).
"""
from __future__ import annotations

import argparse
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ecs_runtime import view  # noqa: E402
from ecs_runtime.config import EcsConfig, load_config  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "view.png")
    parser.add_argument("--size", default="1600x1000")
    args = parser.parse_args()
    if shutil.which("xvfb-run") is None or shutil.which("xdotool") is None:
        print("view_screenshot: needs xvfb-run and xdotool (apt-get install xvfb mesa-vulkan-drivers xdotool)", file=sys.stderr)
        return 2
    summary = view.read_run_summary(args.run_dir / "run.lcmlog")
    config = load_config(EcsConfig, None, [o for o in summary.get("overrides", []) if isinstance(o, str)])
    goal = Path(summary["goal_file"]) if summary.get("goal_file") else None
    view.import_rerun()
    import rerun.blueprint as rrb
    with tempfile.TemporaryDirectory() as tmp:
        rrd = Path(tmp) / "view.rrd"
        view.record_log(args.run_dir / "run.lcmlog", rrd, config, goal,
                        rrb.TimePanel(state="collapsed", timeline=view.TIMELINE, playback_speed=500.0, loop_mode="off"))
        viewer = str(REPO / ".venv" / "bin" / "rerun")
        # The pointer sits at the screen's centre, where it would hover a tooltip into the picture; it is kept on
        # the blank part of the text panel (bottom left) while the viewer starts.
        width, height = (int(v) for v in args.size.split("x"))
        park = f"while :; do xdotool mousemove {width * 45 // 100} {height * 96 // 100}; sleep 0.2; done"
        command = (f"({park}) & {shlex.quote(viewer)} {shlex.quote(str(rrd))} --screenshot-to "
                   f"{shlex.quote(str(args.out))} --window-size {args.size}; kill %1")
        proc = subprocess.run(["xvfb-run", "-a", "-s", f"-screen 0 {args.size}x24", "bash", "-c", command],
                              capture_output=True, text=True, timeout=300)
    if proc.returncode != 0 or not args.out.exists():
        print(f"view_screenshot: the viewer failed: {proc.stderr[-500:]}", file=sys.stderr)
        return 1
    print(f"view_screenshot: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
