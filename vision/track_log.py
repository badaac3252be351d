"""The tracks CSV: one row per robot per frame while its track is tracking or coasting."""

from __future__ import annotations

import csv
from typing import Iterable, TextIO

from .tracker import COASTING, TRACKING, Track

CSV_COLUMNS = ("frame_index", "time_s", "robot_id", "x_m", "y_m", "heading_rad", "vx_mps", "vy_mps", "status")


class TrackCsvWriter:
    """Writes tracks to an open text file under the CSV_COLUMNS header; lost tracks are left out."""

    def __init__(self, stream: TextIO):
        self._writer = csv.writer(stream, lineterminator="\n")
        self._writer.writerow(CSV_COLUMNS)
        self.rows = 0

    def write(self, frame_index: int, time_s: float, tracks: Iterable[Track]) -> None:
        for t in tracks:
            if t.status in (TRACKING, COASTING):
                self._writer.writerow([frame_index, f"{time_s:.6f}", t.robot_id, f"{t.x:.5f}", f"{t.y:.5f}",
                                       f"{t.heading:.5f}", f"{t.vx:.5f}", f"{t.vy:.5f}", t.status])
                self.rows += 1
