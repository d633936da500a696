"""Exceptions and warnings raised by kinlab.

Every error is a :class:`KinlabError`; each concrete class is also a ``ValueError`` or a
``TypeError`` so that ordinary ``except ValueError`` code keeps working.  Messages name the
offending field, the value that was found and what would have been right.
"""

from __future__ import annotations

__all__ = [
    "KeyframeError",
    "KinlabError",
    "KinlabTypeError",
    "KinlabValueError",
    "KinlabWarning",
    "RigFileError",
    "ShapeError",
    "SkeletonError",
    "WeightsError",
]


class KinlabError(Exception):
    """Base class of every error kinlab raises on bad input."""


class KinlabValueError(KinlabError, ValueError):
    """A value has the right type but is not acceptable (NaN, out of range, ...)."""


class KinlabTypeError(KinlabError, TypeError):
    """A value has the wrong type (a string where numbers were expected, ...)."""


class ShapeError(KinlabValueError):
    """An array has the wrong shape."""


class SkeletonError(KinlabValueError):
    """A skeleton is malformed: bad parents, non-rigid rest transforms, bad limits."""


class WeightsError(KinlabValueError):
    """A skinning-weights matrix does not fit the mesh or the skeleton."""


class KeyframeError(KinlabValueError):
    """A keyframe track is empty, unsorted, or has inconsistent values."""


class RigFileError(KinlabValueError):
    """A rig, mesh or weights file could not be parsed; the message names file and field/line."""


class KinlabWarning(UserWarning):
    """Something is suspicious but kinlab can go on (e.g. weights not summing to one)."""
