"""Camera credentials kept out of the configuration: ``source.credentials_file``.

A file (mode 0600, or a systemd credential: ``LoadCredential=rtsp:/etc/rams/rtsp``
in the unit and ``credentials_file = "${CREDENTIALS_DIRECTORY}/rtsp"`` here) holds
one line ``user:password``. It is read when the sources are built and its userinfo
is put into every ``rtsp://`` / ``rtsps://`` URI that has none, a GStreamer
pipeline's ``location=rtsp://...`` included; the configuration, and so every
recording, status and log line made from it, never holds the secret.
"""

from __future__ import annotations

import os
import re
import stat
from urllib.parse import quote

import structlog

from ..errors import ConfigError

log = structlog.get_logger(__name__)

KEY = "source.credentials_file"
_BARE_RTSP = re.compile(r"\b(rtsps?://)(?=[^\s/@'\"]*(?:[/\s'\"]|$))")  # an authority without '@'


def read_credentials(path: str) -> str:
    """``user:password`` from ``path`` (``$VARS`` expanded), percent-encoded for a URI.

    A file that cannot be read is a configuration error (exit 78: systemd does not restart).
    """
    expanded = os.path.expandvars(path)
    if "$" in expanded:
        raise ConfigError(KEY, [f"{path}: a variable in it is not set (CREDENTIALS_DIRECTORY outside systemd?)"])
    if not os.path.isabs(expanded):
        raise ConfigError(KEY, [f"{path}: must be an absolute path"])
    try:
        fd = os.open(expanded, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise ConfigError(KEY, [f"{expanded}: not a regular file"])
            text = os.read(fd, 4096).decode("utf-8")
        finally:
            os.close(fd)
    except OSError as exc:
        raise ConfigError(KEY, [f"{expanded}: cannot read: {exc.strerror or exc}"]) from None
    except UnicodeDecodeError:
        raise ConfigError(KEY, [f"{expanded}: not UTF-8 text"]) from None
    if st.st_mode & 0o077:
        log.warning("credentials file is readable by others; chmod 600 it", path=expanded, mode=oct(st.st_mode & 0o777))
    line = text.splitlines()[0].strip() if text.strip() else ""
    user, sep, password = line.partition(":")
    if not sep or not user:
        raise ConfigError(KEY, [f"{expanded}: expected one line user:password"])
    return f"{quote(user, safe='')}:{quote(password, safe='')}"


def with_credentials(uri: str, userinfo: str) -> str:
    """``uri`` with ``userinfo`` put into each RTSP URI in it that carries none."""
    return _BARE_RTSP.sub(lambda m: f"{m.group(1)}{userinfo}@", uri)
