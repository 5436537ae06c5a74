"""The model registry: every net's name, display name and one-line summary, in table order.

Torch-free, so the CLI, the training config and the report can name and check nets without
importing torch; `fusionnav.models.nets.MODELS` holds the classes under the same names.
"""

from __future__ import annotations

from fusionnav.errors import UserError

MODEL_NAMES = ("netemb", "netconemb", "netgated")
DISPLAY_NAMES = {"netemb": "NetEmb", "netconemb": "NetConEmb", "netgated": "NetGated"}
SUMMARIES = {
    "netemb": "per-modality FC embedding, then concat (the paper's net)",
    "netconemb": "concat right after the trunks, then FC",
    "netgated": "gated fusion of the two embeddings",
}


def check_model(name: str) -> str:
    if name not in MODEL_NAMES:
        raise UserError(f"unknown model {name!r}; choose one of {', '.join(MODEL_NAMES)}")
    return name
