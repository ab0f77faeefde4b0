"""The renderer a closed-loop trial records in its run manifest.

The manifest itself (:class:`~nrtool.core.documents.RunManifest`, its reader and writer) is a
typed document of :mod:`nrtool.core.documents.manifest`; what it needs from the experiment
layer is the renderer a parameter set asks for (``simulation.md`` §5: record the renderer with
any result; :mod:`nrtool.sim.camera`).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache

from nrtool.errors import ConfigError
from nrtool.experiments.params import resolve_params

__all__ = ["RENDERER", "RENDERERS", "renderer_label"]

#: Renderers of closed-loop trials by ``camera.renderer``.
RENDERERS: dict[str, str] = {
    "raster": "nrtool raster (TinyRenderer's image model, numba)",
    "tiny": "pybullet ER_TINY_RENDERER",
    "egl": "pybullet eglRenderer (ER_BULLET_HARDWARE_OPENGL)",
}
#: The renderer of trials that do not choose one (``CameraConfig.renderer``'s default).
RENDERER = RENDERERS["raster"]


def renderer_label(params: str | None, overrides: Sequence[str] = ()) -> str:
    """The renderer a trial with parameter set ``params`` and ``overrides`` asks for.

    A trial whose EGL plugin fails falls back to TinyRenderer; its ``metrics.json``
    (``meta.renderer``) records the renderer that actually drew.
    """
    return _renderer_label(params, tuple(overrides))


@cache  # a recipe asks for every run's label; most runs share their set and overrides
def _renderer_label(params: str | None, overrides: tuple[str, ...]) -> str:
    try:
        name = resolve_params(params, overrides).loop.camera.renderer
    except ConfigError:  # the run itself reports a bad set; the manifest keeps the default
        return RENDERER
    return RENDERERS.get(name, name)
