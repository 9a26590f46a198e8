"""Pack a training run to share or ship: weights alone, with the record config.

Run: ``python tools/pack_run.py RUN OUT`` (model/run_files.pack_run: OUT scores, loads as a
Policy and starts another run with --init as RUN does, without RUN's training shards).
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

from nova_data.drive.model.run_files import pack_run

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a nova-data train run folder")
    parser.add_argument("out", type=Path, help="the packed run's folder (must not exist)")
    args = parser.parse_args()
    out = pack_run(args.run, args.out)
    weights = (out / "checkpoint.pt").read_bytes()
    digest = hashlib.sha256(weights).hexdigest()
    print(f"{out}: checkpoint.pt {len(weights) / 1e6:.2f} MB, sha256 {digest}")
