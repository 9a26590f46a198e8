"""py123d's own nuScenes conversion of a dataroot (run by the py123d venv's interpreter:
``python convert.py NUSCENES_DATAROOT PY123D_DATA_ROOT [CONFIG]``, CONFIG the py123d
dataset config, default ``nuscenes-mini``).

Runs the ``py123d-conversion`` command installed beside this interpreter, one process,
sequentially. py123d exits 0 when it converts nothing (its loggers are off and per-log
errors are swallowed), so this script checks that every scene of the dataroot became a
log with a ``sync.arrow`` and exits 1 naming the ones that did not.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path


def main() -> None:
    dataroot, out = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve()
    config = sys.argv[3] if len(sys.argv) > 3 else "nuscenes-mini"
    version = "v1.0-mini" if "mini" in config else "v1.0-trainval"
    cli = Path(sys.executable).parent / "py123d-conversion"
    env = {**os.environ, "NUSCENES_DATA_ROOT": str(dataroot), "PY123D_DATA_ROOT": str(out)}
    done = subprocess.run(
        [str(cli), f"dataset={config}", "execution=sequential_executor"],
        env=env,
        capture_output=True,
        text=True,
        cwd=out.parent,
    )
    sys.stderr.write(done.stderr[-4000:])
    if done.returncode:
        raise SystemExit(f"py123d-conversion exited {done.returncode}")
    scenes = [s["name"] for s in json.loads((dataroot / version / "scene.json").read_text())]
    logs = {p.parent.name for p in out.glob("logs/*/*/sync.arrow")}
    missing = sorted(set(scenes) - logs)
    if missing:
        raise SystemExit(f"py123d converted no log for {missing} (it reports nothing itself)")
    print(json.dumps(sorted(logs)))


if __name__ == "__main__":
    main()
