"""Image files decoded from their bytes, read only when they are regular files.

cv2.imread opens the path itself, so a FIFO named ``b.png`` in an image folder
blocked it (and the capture thread or the replay with it) forever. The bytes
are read through filekind.read_regular instead, then decoded with
cv2.imdecode, which applies the same checks (EXIF orientation,
CV_IO_MAX_IMAGE_PIXELS) as imread.
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from .filekind import NotRegularFile, read_regular


def read_image(path: str | os.PathLike[str]) -> tuple[np.ndarray | None, str]:
    """(BGR image, "") or (None, why it is not one): not a regular file, unreadable, not an image.

    The decoder raises for a header that claims more than
    CV_IO_MAX_IMAGE_PIXELS; that is one unreadable image too.
    """
    try:
        data = read_regular(path)
    except NotRegularFile as exc:
        return None, str(exc)
    except OSError as exc:
        return None, f"cannot read: {exc.strerror or exc}"
    if not data:
        return None, "an empty file"
    try:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    except cv2.error as exc:  # an oversized header, a decoder assertion, an empty file
        return None, f"{type(exc).__name__}: {exc}"
    return (image, "") if image is not None else (None, "not a readable image")
