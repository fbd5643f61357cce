"""Take a screenshot of a .rrd as a user sees it: a headless Rerun viewer, driven over its local API.

`rerun FILE --headless --screenshot-to PNG` shoots after a fixed delay, often before a recording
with a few hundred entities has loaded on a software renderer. This script starts the same
headless viewer (bound to 127.0.0.1), waits until the recording is loaded, moves the time cursor
to `--time` seconds of sim time, and then saves the screenshot.

    .venv/bin/python scripts/rrd_screenshot.py episode.rrd docs/episode.png \
        [--time 60] [--size 1280x720] [--port 9877]

Needs a Vulkan driver (Debian: `apt-get install mesa-vulkan-drivers`, the llvmpipe software
renderer is enough). Run `rerun analytics disable` once to keep the viewer from sending usage data.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rrd")
    ap.add_argument("png")
    ap.add_argument("--time", type=float, default=None, help="sim_time in seconds to show (default: viewer's)")
    ap.add_argument("--size", default="1280x720", help="window size in logical points, WxH")
    ap.add_argument("--port", type=int, default=9877)
    ap.add_argument("--settle", type=float, default=3.0, help="seconds to let the views draw before the shot")
    ap.add_argument("--rerun", default=str(Path(sys.executable).with_name("rerun")), help="the rerun executable")
    args = ap.parse_args(argv)

    from rerun.experimental import ViewerClient

    rrd = Path(args.rrd).resolve()
    png = Path(args.png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    cmd = [args.rerun, "--headless", "--bind", "127.0.0.1", "--port", str(args.port), "--renderer", "vulkan",
           "--window-size", args.size, "--hide-welcome-screen", str(rrd)]
    # Own process group: the `rerun` entry point runs the viewer binary as a child, and both must go.
    viewer = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                              env={**os.environ, "XDG_RUNTIME_DIR": os.environ.get("XDG_RUNTIME_DIR", "/tmp")})
    try:
        client = None
        deadline = time.monotonic() + 60.0
        while client is None:
            try:
                client = ViewerClient.connect(f"rerun+http://127.0.0.1:{args.port}/proxy")
                client.get_state()
            except Exception:
                client = None
                if time.monotonic() > deadline or viewer.poll() is not None:
                    raise SystemExit(f"the headless viewer did not come up: {' '.join(cmd)}") from None
                time.sleep(0.5)
        # Wait until the recording is there: its sim_time timeline reaches the end of the episode
        # (the file loads progressively), or stops growing.
        last_end: int | None = -1
        while time.monotonic() < deadline:
            ends = [tl.end for rec in client.get_state().recordings for tl in rec.timelines if tl.name == "sim_time"]
            if ends and ends[0] == last_end:
                break
            last_end = ends[0] if ends else None
            time.sleep(1.0)
        if args.time is not None:
            client.set_time("sim_time", duration=args.time, play_state="paused")
        time.sleep(args.settle)
        client.save_screenshot(str(png))
        print(f"screenshot: {png}")
    finally:
        try:
            os.killpg(viewer.pid, signal.SIGTERM)
            viewer.wait(timeout=10)
        except ProcessLookupError:
            pass
        except subprocess.TimeoutExpired:
            os.killpg(viewer.pid, signal.SIGKILL)
    return 0


if __name__ == "__main__":
    sys.exit(main())
