"""Loading FLEX files safely: weights only, never code.

``torch.load(weights_only=False)`` runs whatever a pickle asks for, so a crafted ``.pt``
could execute code when handed to ``flex.load`` or ``eval.run --weights``. Every FLEX file
(the exported weights and the training checkpoint ``last.pt``) is read here with
``weights_only=True`` (tensors, dicts, lists, strings and numbers only) and checked against
what this project writes; anything else is a :class:`WeightsError` with one line naming the
file and what is wrong.
"""
from __future__ import annotations

import json
from pathlib import Path

import torch

#: the ``format`` tag of exported weights (flex.train.export_weights)
EXPORT_FORMAT = "flexstudio-flex-v1"


class WeightsError(ValueError):
    """A FLEX file that cannot be used (the message is one line)."""


def first_line(e: BaseException, limit: int = 160) -> str:
    """The first line of an exception's message (its type name when it has none)."""
    return (str(e).strip().splitlines() or [type(e).__name__])[0][:limit]


def plain(obj):
    """``obj`` with numpy scalars and other non-JSON leaves turned into plain Python
    (history records, argparse values), so the file it goes into loads with weights_only."""
    return json.loads(json.dumps(obj, default=lambda v: v.item() if hasattr(v, "item") else str(v)))


def read(path, kind: str = "weights") -> dict:
    """The dict stored in a FLEX file, read with ``weights_only=True``.

    kind: "weights" (an exported file or a checkpoint: needs ``config`` and ``state_dict``
    or ``model``) or "checkpoint" (needs what ``flex.train --resume`` restores)."""
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"FLEX weights not found at {path}; train with `python -m flex.train --export {path}`")
    if path.stat().st_size == 0:
        raise WeightsError(f"{path} is empty (0 bytes); expected FLEX weights written by flex.train")
    try:
        st = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # pickle, zip, EOF and torch's own errors: all mean "not a usable file"
        first = first_line(e)
        import zipfile
        if not zipfile.is_zipfile(path) and path.read_bytes()[:1] != b"\x80":
            # torch files are zip archives (older ones a pickle, protocol 2+ starts 0x80)
            first = "not a torch file (neither a zip archive nor a pickle: truncated or another format)"
        elif "Weights only load failed" in first or "Unsupported global" in str(e):
            first = "it asks to run code or build objects, refused (only tensors, dicts, lists, strings and numbers load)"
        raise WeightsError(f"{path} is not a loadable FLEX file: {first}") from None
    if not isinstance(st, dict):
        raise WeightsError(f"{path} is not a FLEX file: it holds a {type(st).__name__}, expected a dict")
    need = {"weights": [("config",), ("state_dict", "model")],
            "checkpoint": [("model",), ("disc",), ("opt_g",), ("opt_d",), ("step",), ("config",), ("history",)]}[kind]
    missing = [" or ".join(alt) for alt in need if not any(a in st for a in alt)]
    if missing:
        raise WeightsError(f"{path} is not a FLEX {kind} file: no {', '.join(missing)} entry (keys: {', '.join(sorted(map(str, st))[:8])})")
    state = st.get("state_dict", st.get("model"))
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise WeightsError(f"{path}: the weights entry is not a dict of tensors")
    if not isinstance(st["config"], dict):
        raise WeightsError(f"{path}: the config entry is not a dict")
    return st


def float_state(st: dict) -> dict:
    """The generator weights of a file read by :func:`read` (an exported file's
    ``state_dict`` or a checkpoint's ``model``), floating tensors as float32 (exports are fp16)."""
    state = st["state_dict"] if "state_dict" in st else st["model"]
    return {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
