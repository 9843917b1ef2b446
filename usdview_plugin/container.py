"""The plugin's menus and commands, without a hard dependency on usdview.

:class:`EnvyDepthPluginLogic` implements the two PluginContainer hooks
(``pxr.Usdviewq.plugin.PluginContainer``): ``registerPlugins`` registers
the commands, ``configureView`` builds the *EnvyDepth* menu. The commands
import the panel (Qt) and the adapter only when they run.
"""

from __future__ import annotations

__all__ = ["EnvyDepthPluginLogic", "MENU", "COMMAND_ANNOTATE", "COMMAND_LIGHT_LIMIT"]

MENU = "EnvyDepth"
COMMAND_ANNOTATE = "EnvyDepth.AnnotateDomeLight"
COMMAND_LIGHT_LIMIT = "EnvyDepth.StormLightLimit"


class EnvyDepthPluginLogic:
    """Mixed into usdview's PluginContainer by :mod:`usdview_plugin`."""

    _annotator = None

    def registerPlugins(self, plugRegistry, usdviewApi):
        # The stage is not open yet here (plugins load first): keep the API.
        self._usdviewApi = usdviewApi
        self._annotate = plugRegistry.registerCommandPlugin(
            COMMAND_ANNOTATE, "Annotate Dome Light…", self.annotate,
            "Paint strokes on the selected DomeLight's probe (or the stage's first "
            "DomeLight) and write local lights and proxies into this stage")
        self._light_limit = plugRegistry.registerCommandPlugin(
            COMMAND_LIGHT_LIMIT, "About Storm's light limit…", self.light_limit,
            "Storm shades at most 16 lights by default; how to see them all")

    def configureView(self, plugRegistry, plugUIBuilder):
        menu = plugUIBuilder.findOrCreateMenu(MENU)
        menu.addItem(self._annotate)
        menu.addSeparator()
        menu.addItem(self._light_limit)

    def annotator(self, usdviewApi):
        """The one :class:`~.adapter.UsdviewAnnotator` (created on first use)."""
        if self._annotator is None:
            from .adapter import UsdviewAnnotator
            self._annotator = UsdviewAnnotator(usdviewApi)
        return self._annotator

    def annotate(self, usdviewApi):
        return self.annotator(usdviewApi).annotate()

    def light_limit(self, usdviewApi):
        return self.annotator(usdviewApi).explain_light_limit()
