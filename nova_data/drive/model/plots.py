"""A PNG loss curve drawn with OpenCV (no plotting dependency)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

__all__ = ["loss_curve"]


def loss_curve(metrics_jsonl: Path, out_png: Path, size: tuple[int, int] = (640, 360)) -> None:
    """Training loss (blue) and the validation action loss (orange; standardised MSE) against
    the step, log scale."""
    rows = [
        json.loads(line) for line in Path(metrics_jsonl).read_text().splitlines() if line.strip()
    ]
    train = [(r["step"], r["loss"]) for r in rows if "loss" in r]
    val = [(r["step"], r["val_action"]) for r in rows if "val_action" in r]
    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    pts_all = train + val
    if pts_all:
        steps = np.array([s for s, _ in pts_all], float)
        vals = np.log10(np.maximum([v for _, v in pts_all], 1e-8))
        s0, s1 = steps.min(), max(steps.max(), steps.min() + 1)
        v0, v1 = vals.min(), max(vals.max(), vals.min() + 1e-3)

        def px(s, v):
            return int(40 + (s - s0) / (s1 - s0) * (w - 60)), int(
                h - 30 - (np.log10(max(v, 1e-8)) - v0) / (v1 - v0) * (h - 60)
            )

        for series, colour in ((train, (200, 90, 30)), (val, (30, 140, 255))):
            if len(series) > 1:
                cv2.polylines(
                    img, [np.array([px(s, v) for s, v in series], np.int32)], False, colour, 2
                )
            elif series:
                cv2.circle(img, px(*series[0]), 4, colour, -1)
    cv2.putText(
        img,
        "loss (blue: train, orange: val action loss, standardised), log scale",
        (40, 20),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    if not cv2.imwrite(str(out_png), img):
        raise OSError(f"{out_png}: could not write the PNG")
