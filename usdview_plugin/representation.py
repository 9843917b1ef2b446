"""The *Show … Representation* commands: switch the reconstruction in the
open stage between its ``lights`` and ``emissive`` representations.

The selection goes into the stage's session layer
(:func:`envydepth_usd.usd.dome.show_representation`): usdview's data model
sees the change and Hydra redraws; no file is written (``envydepth info
STAGE --representation NAME`` changes the file). No Qt here: the message
goes to usdview's status line.
"""

from __future__ import annotations

__all__ = ["switch_representation", "STORM_NOTE"]

#: What Storm (usdview's default renderer) does with each representation.
STORM_NOTE = {
    "emissive": "Storm draws the emissive proxies with the probe's radiance (what a camera or a "
                "mirror sees) and has no light cap to hit, but it lights other geometry only "
                "from the dome and the sun, without shadows; judge the lighting in a path "
                "tracer (Cycles, RenderMan, Arnold).",
    "lights": "Storm shades at most HDST_MAX_LIGHTS lights (16 by default): see About Storm's "
              "light limit….",
}


def switch_representation(api, name: str) -> str:
    """Show representation ``name`` in ``api.stage``; the message shown."""
    from envydepth_usd.errors import InputError
    from envydepth_usd.usd import dome

    stage = api.stage
    if stage is None:
        text = "Open a stage first: there is no EnvyDepth reconstruction to switch."
    else:
        try:
            before = dome.show_representation(stage, name)
        except InputError as e:
            text = str(e)
        else:
            text = (f"EnvyDepth: showing the {name} representation"
                    + (f" (was {before})" if before and before != name else "")
                    + f". {STORM_NOTE[name]}")
    if hasattr(api, "PrintStatus"):
        api.PrintStatus(text)
    return text
