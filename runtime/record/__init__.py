"""The run folder: the recordings (bus.mcap, camera.mkv, frames.csv), deterministic replay, plots and the
annotated video, and the Foxglove view (recorded and live).

Imports: runtime.config, runtime.nodes and every lower package.
"""
