"""A first guess in one click: a whole annotation document proposed from the
probe and the camera height (``envydepth propose``).

The proposal is made of ordinary strokes and primitives, so the artist edits
it like their own: :mod:`.regions` tells the surfaces apart with the selection
engine, :mod:`.painting` paints them as strokes, :mod:`.layout` decides the
scene, estimates the ceiling and builds the document. Pure numpy; no Qt, no pxr.
"""

from .layout import SCENES, SKY_SHARE, CeilingEstimate, Proposal, decide_scene, estimate_ceiling, propose

__all__ = ["SCENES", "SKY_SHARE", "CeilingEstimate", "Proposal", "decide_scene", "estimate_ceiling",
           "propose"]
