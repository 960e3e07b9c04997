"""The synthetic camera under the name the team contract gives it.

The implementation is :class:`ballplate.deploy.camera.SyntheticCamera` (it shares the ``Camera``
interface
and ``Frame`` type with the OpenCV camera); this module only re-exports it.
"""

from ballplate.deploy.camera import Frame, SyntheticCamera

__all__ = ["Frame", "SyntheticCamera"]
