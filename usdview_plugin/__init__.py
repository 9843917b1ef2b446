"""usdview plugin hosting the EnvyDepth panel.

usdview finds it through ``plugInfo.json`` (this folder on
``PXR_PLUGINPATH_NAME``, the repository root on ``PYTHONPATH``;
``envydepth usdview`` sets both). It adds an **EnvyDepth** menu with
*Annotate Dome Light…* (the panel as a dock, on the selected DomeLight's
texture, or the stage's first DomeLight), *Show Lights Representation* /
*Show Emissive Representation* (the reconstruction's ``representation``
variant, switched in the session layer) and *About Storm's light limit…*.

``pxr.Usdviewq`` exists only in full USD builds (usd-core from PyPI has no
usdview): importing this package never needs it. The container class, whose
base usdview requires, is defined only when ``pxr.Usdviewq`` imports; the
menus and commands live in :class:`~.container.EnvyDepthPluginLogic`, which
the tests drive with a stand-in API. The panel and Qt are imported only when
the command runs.
"""

from .container import COMMAND_ANNOTATE, COMMAND_LIGHT_LIMIT, COMMAND_SHOW, MENU, EnvyDepthPluginLogic

__all__ = ["EnvyDepthPluginLogic", "MENU", "COMMAND_ANNOTATE", "COMMAND_LIGHT_LIMIT",
           "COMMAND_SHOW"]

try:
    from pxr.Usdviewq.plugin import PluginContainer
except ImportError:          # usd-core: no usdview, nothing to register
    PluginContainer = None

if PluginContainer is not None:
    from pxr import Tf

    class EnvyDepthContainer(EnvyDepthPluginLogic, PluginContainer):
        """The container usdview instantiates (TfType ``usdview_plugin.EnvyDepthContainer``)."""

    Tf.Type.Define(EnvyDepthContainer)
    __all__.append("EnvyDepthContainer")
