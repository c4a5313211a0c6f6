"""raysplit in napari (``pip install 'raysplit[napari]'``): an npe2 plugin named ``raysplit``.

- A reader for every format :meth:`raysplit.Volume.load` reads: an Image layer whose ``scale``
  is the volume's spacing and ``translate`` its origin, in napari's (z, y, x) order.
- A dock widget (:class:`RenderWidget`) that renders the selected Image layer's current 3D view
  with raysplit: napari's camera becomes a :class:`raysplit.Camera` (:func:`camera_from_napari`),
  the layer's colormap, contrast limits and opacity a :class:`raysplit.TransferFunction`
  (:func:`tf_from_layer`) — or raysplit's own TF editor (:class:`TfEditor`, control points
  over the layer's histogram); previews while the camera moves, the exact frame at rest, and
  Save PNG (the exact frame with its scene).
"""

from ._convert import camera_from_napari, mirrored, tf_from_layer, volume_from_layer

__all__ = ["RenderWidget", "TfEditor", "camera_from_napari", "mirrored", "tf_from_layer", "volume_from_layer"]


def __getattr__(name):
    # The widgets import Qt: only when asked for.
    if name == "RenderWidget":
        from ._widget import RenderWidget

        return RenderWidget
    if name == "TfEditor":
        from ._tf_editor import TfEditor

        return TfEditor
    raise AttributeError(name)
