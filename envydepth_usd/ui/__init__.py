"""The interactive annotation panel (PySide6; PySide2 where usdview uses it).

Napari-style split: :mod:`.model` (the document, its layers and edits) and
:mod:`.engine` (propagation) are plain Python with no Qt; the Qt modules
observe them. Every Qt import goes through :mod:`.qt`.

============================  ==================================================
module                        contents
============================  ==================================================
:mod:`.qt`                    the binding shim (PySide6, else PySide2)
:mod:`.model`                 ``Document``: annotations, layers, edits, events
:mod:`.display`               tone mapping for the screen (Reinhard + OCIO view)
:mod:`.geometry`              brush footprint on the sphere, seam unwrapping
:mod:`.files`                 open any input, recovery files
:mod:`.engine`                ``PropagationEngine``: strokes -> partition, 3D preview
:mod:`.worker`                the worker thread (latest edit wins)
:mod:`.probe_view`            the painted probe (QPainter)
:mod:`.layers_panel`          layer list and primitive editor
:mod:`.preview3d`             the VPL point cloud (QPainter, no OpenGL)
:mod:`.panel`                 ``EnvyDepthPanel``: everything composed, files, undo
:mod:`.app`                   ``MainWindow`` and :func:`~.app.run` (``envydepth gui``)
============================  ==================================================
"""
