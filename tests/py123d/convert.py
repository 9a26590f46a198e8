"""py123d's own conversion of a nuScenes dataroot or an AV2 Sensor root (run by the py123d
venv's interpreter: ``python convert.py DATASET_ROOT PY123D_DATA_ROOT [CONFIG]``, CONFIG
the py123d dataset config: ``nuscenes-mini`` (the default), ``nuscenes`` or ``av2-sensor``).

Runs the ``py123d-conversion`` command installed beside this interpreter, one process,
sequentially. py123d exits 0 when it converts nothing (its loggers are off and per-log
errors are swallowed), so this script checks that every scene (nuScenes) or log (AV2) of
the dataset became a log with a ``sync.arrow`` and exits 1 naming the ones that did not.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path


def main() -> None:
    dataroot, out = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve()
    out.mkdir(parents=True, exist_ok=True)
    config = sys.argv[3] if len(sys.argv) > 3 else "nuscenes-mini"
    cli = Path(sys.executable).parent / "py123d-conversion"
    env = {**os.environ, "PY123D_DATA_ROOT": str(out)}
    args = [str(cli), f"dataset={config}", "execution=sequential_executor"]
    if config.startswith("av2"):
        # py123d reads <AV2_DATA_ROOT>/sensor/<split>/<log_id>; only the splits present.
        env["AV2_DATA_ROOT"] = str(dataroot)
        splits = [p.name for p in sorted((dataroot / "sensor").iterdir()) if p.is_dir()]
        args.append(f"dataset.parser.splits=[{','.join(f'av2-sensor_{s}' for s in splits)}]")
        scenes = [p.name for s in splits for p in (dataroot / "sensor" / s).iterdir()]
    else:
        env["NUSCENES_DATA_ROOT"] = str(dataroot)
        version = "v1.0-mini" if "mini" in config else "v1.0-trainval"
        scene_file = dataroot / version / "scene.json"
        scenes = [s["name"] for s in json.loads(scene_file.read_text())]
    done = subprocess.run(
        args,
        env=env,
        capture_output=True,
        text=True,
        cwd=out.parent,
    )
    sys.stderr.write(done.stderr[-4000:])
    if done.returncode:
        raise SystemExit(f"py123d-conversion exited {done.returncode}")
    logs = {p.parent.name for p in out.glob("logs/*/*/sync.arrow")}
    missing = sorted(set(scenes) - logs)
    if missing:
        raise SystemExit(f"py123d converted no log for {missing} (it reports nothing itself)")
    print(json.dumps(sorted(logs)))


if __name__ == "__main__":
    main()
