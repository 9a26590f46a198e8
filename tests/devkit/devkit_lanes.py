"""The lanes of a map expansion as the official nuscenes-devkit reads them, for nova-data's
vector-map tests to compare.

Runs in the devkit's own venv: ``python devkit_lanes.py DATAROOT LOCATION RESOLUTION_M``
prints one JSON line: for every lane and lane connector token, ``points`` (the (x, y) of
``NuScenesMap.discretize_lanes`` at RESOLUTION_M), ``outgoing`` and ``incoming``
(``get_outgoing_lane_ids`` / ``get_incoming_lane_ids``).
"""

from __future__ import annotations

import json
import sys

from nuscenes.map_expansion.map_api import NuScenesMap


def main(dataroot: str, location: str, resolution_m: float) -> None:
    nmap = NuScenesMap(dataroot=dataroot, map_name=location)
    tokens = [rec["token"] for rec in nmap.lane + nmap.lane_connector]
    poses = nmap.discretize_lanes(tokens, resolution_m)
    out = {
        token: {
            "points": [[float(p[0]), float(p[1])] for p in poses[token]],
            "outgoing": list(nmap.get_outgoing_lane_ids(token)),
            "incoming": list(nmap.get_incoming_lane_ids(token)),
        }
        for token in tokens
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]))
