"""Opening an ONNX graph: the one onnxruntime set-up for every graph the project runs (policies, evaders).

`open_graph(path)` gives the CPU inference session (its thread counts set, errors as ValueError naming
the file), the graph's bytes and the JSON model card it carries under CARD_KEY (models/model_card.py
describes the card), if any.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

CARD_KEY = "sharkswarm.model_card"  # the metadata_props key of a graph's model card


@dataclass(frozen=True)
class Graph:
    path: Path
    blob: bytes  # the file's bytes (its sha256 names the model)
    session: object  # onnxruntime.InferenceSession
    card: str | None  # the model card's JSON text, None without one

    def card_dict(self) -> dict:
        """The model card as a dict; ValueError without a readable one."""
        try:
            return json.loads(self.card)
        except (TypeError, ValueError):
            raise ValueError(f"{str(self.path)!r} has no readable sharkswarm model card "
                             f"(metadata key {CARD_KEY!r})") from None


def open_graph(path: str | Path, what: str = "graph", threads: int = 1) -> Graph:
    """The graph at `path` on onnxruntime's CPU provider (`threads` intra-op threads, one inter-op);
    FileNotFoundError if there is no file, ValueError if onnxruntime cannot load it. `what` names it in
    errors ("policy graph", "learned evader graph")."""
    import onnxruntime as ort

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} {str(path)!r} does not exist")
    blob = path.read_bytes()
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    try:
        session = ort.InferenceSession(blob, options, providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own exception types
        raise ValueError(f"{str(path)!r} is not a loadable ONNX graph: {err}") from None
    return Graph(path, blob, session, session.get_modelmeta().custom_metadata_map.get(CARD_KEY))
