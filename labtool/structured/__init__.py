"""Structured light: display and projector coding (Gray codes), decoding, correspondences.

>>> from labtool.structured import graycode
>>> len(graycode.patterns(1366, 768))
44
"""

from . import graycode
from .graycode import Correspondences, GrayDecode, correspondences, decode, frame_count, patterns

__all__ = [
    "Correspondences",
    "GrayDecode",
    "correspondences",
    "decode",
    "frame_count",
    "graycode",
    "patterns",
]
