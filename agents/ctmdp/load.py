"""Load a CTMDP from MODEL.json, Storm's DRN or PRISM's explicit .tra, chosen by file extension."""

from __future__ import annotations

from pathlib import Path

from tlswarm.agents.ctmdp.limits import MAX_STATES, MAX_TRANSITIONS, check_file
from tlswarm.agents.ctmdp.model import CTMDP

FORMATS = {".json": "MODEL.json", ".drn": "Storm DRN", ".tra": "PRISM explicit (.tra/.lab/.sta)"}


def load_model(
    path: str | Path, *, max_states: int = MAX_STATES, max_transitions: int = MAX_TRANSITIONS
) -> CTMDP:
    """The model in the file, read by its extension (.json, .drn, .tra); the file's size,
    its states and transitions are checked against the limits first (docs/ctmdp.md)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext in FORMATS:
        check_file(path, max_transitions)
    limits = {"max_states": max_states, "max_transitions": max_transitions}
    if ext == ".json":
        return CTMDP.load(path, **limits)
    # the readers are imported by extension: MODEL.json, the common case, needs neither
    if ext == ".drn":
        from tlswarm.agents.ctmdp.drn import load_drn

        return load_drn(path, **limits)
    if ext == ".tra":
        from tlswarm.agents.ctmdp.prism import load_explicit

        return load_explicit(path, **limits)
    from tlswarm.agents.ctmdp.drn import ModelFormatError

    raise ModelFormatError(
        f"{path}: unknown model format {ext or '(no extension)'!r}; expected "
        + ", ".join(f"{e} ({what})" for e, what in FORMATS.items())
    )
