"""The plugin's menus and commands, without a hard dependency on usdview.

:class:`EnvyDepthPluginLogic` implements the two PluginContainer hooks
(``pxr.Usdviewq.plugin.PluginContainer``): ``registerPlugins`` registers
the commands, ``configureView`` builds the *EnvyDepth* menu. The commands
import the panel (Qt) and the adapter only when they run.
"""

from __future__ import annotations

__all__ = ["EnvyDepthPluginLogic", "MENU", "COMMAND_ANNOTATE", "COMMAND_LIGHT_LIMIT",
           "COMMAND_SHOW"]

MENU = "EnvyDepth"
COMMAND_ANNOTATE = "EnvyDepth.AnnotateDomeLight"
COMMAND_LIGHT_LIMIT = "EnvyDepth.StormLightLimit"
#: One command per representation: name -> command.
COMMAND_SHOW = {"lights": "EnvyDepth.ShowLights", "emissive": "EnvyDepth.ShowEmissive"}
_SHOW_TEXT = {
    "lights": ("Show Lights Representation",
               "The reconstruction as cluster lights and the residual dome"),
    "emissive": ("Show Emissive Representation",
                 "The reconstruction as emissive proxies textured with the probe and the "
                 "filled dome"),
}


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
        self._show = {
            name: plugRegistry.registerCommandPlugin(
                command, _SHOW_TEXT[name][0], lambda api, n=name: self.show(api, n),
                _SHOW_TEXT[name][1])
            for name, command in COMMAND_SHOW.items()}

    def configureView(self, plugRegistry, plugUIBuilder):
        menu = plugUIBuilder.findOrCreateMenu(MENU)
        menu.addItem(self._annotate)
        menu.addSeparator()
        for command in self._show.values():
            menu.addItem(command)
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

    def show(self, usdviewApi, name):
        """*Show … Representation* (:mod:`.representation`; no Qt needed)."""
        from .representation import switch_representation
        return switch_representation(usdviewApi, name)
