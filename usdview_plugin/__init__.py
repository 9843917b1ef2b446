"""usdview plugin hosting the EnvyDepth panel (planned; see the GUI issue).

It will hold only a ``PluginContainer`` subclass and its ``Tf.Type.Define``
call, with ``pxr.Usdviewq`` imported lazily, so that importing this package
never requires usdview (usd-core ships no ``pxr.Usdviewq``;
shared/reference/usd-notes.md, section 1).
"""
