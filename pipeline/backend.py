"""Where the tracking store is: the project's embedded one, or a team's MLflow server.

The default is embedded: ``sqlite:///<root>/mlflow.db`` with artefacts under ``<root>/mlruns/``
(:mod:`pipeline.tracking`). One switch moves every stage, ``reinvbc pull`` and ``make ui`` to a shared store:
``MLFLOW_TRACKING_URI``, MLflow's own variable, set to

- a tracking server, ``http://host:port`` (or ``https://``), started with ``--serve-artifacts`` so that it also
  stores the artefacts (``reinvbc server`` starts one on PostgreSQL for trying it out: :mod:`pipeline.server`), or
- a database the stages reach themselves, ``postgresql://user@host:port/db`` (artefacts then go to the
  experiment's artefact location, set by whoever created it; in a fresh database MLflow's default, ``./mlruns`` in
  the working folder: a server is the documented way).

A value of any other kind is refused in one line (a typo must not log to a new folder). An explicit ``root``
(``reinvbc ui --root``, the screenshots) always means that folder's embedded store. Pure: reads the environment only.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from urllib.parse import urlsplit

ENV = "MLFLOW_TRACKING_URI"  #: the one switch
SERVER_SCHEMES = ("http", "https")  #: a tracking server
DATABASE_SCHEMES = ("postgresql", "postgresql+psycopg2", "mysql", "mysql+pymysql", "mssql")  #: a database URI


class TrackingUriError(ValueError):
    """``MLFLOW_TRACKING_URI`` names no tracking server or database."""


def embedded_uri(root: Path) -> str:
    """The embedded store's URI in project folder ``root``."""
    return f"sqlite:///{Path(root) / 'mlflow.db'}"


def shared_uri(env: Mapping[str, str] | None = None, root: Path | None = None) -> str | None:
    """The team's tracking URI from ``MLFLOW_TRACKING_URI``, or None for the embedded store: unset, empty, or the
    embedded store of ``root`` itself (set by hand, or by an older MLflow caller).

    Raises :class:`TrackingUriError` for a value that is neither a server address nor a database URI; another
    ``sqlite:`` or ``file:`` store is refused too, since the embedded store is the default and lives in the
    project folder."""
    value = (os.environ if env is None else env).get(ENV, "").strip()
    if not value or (root is not None and value == embedded_uri(root)):
        return None
    parts = urlsplit(value)
    scheme = parts.scheme.lower()
    if scheme in SERVER_SCHEMES and parts.hostname:
        return value.rstrip("/")
    if scheme in DATABASE_SCHEMES and parts.hostname:
        return value
    hint = " (unset it for the project's own mlflow.db)" if scheme in ("sqlite", "file", "") else ""
    raise TrackingUriError(f"{ENV}={value!r}: not a tracking server (http://host:port) or a database URI "
                           f"(postgresql://user@host:port/db){hint}")


def is_server(uri: str | None) -> bool:
    """Whether ``uri`` is a tracking server (which also serves artefacts) rather than a database."""
    return bool(uri) and urlsplit(uri).scheme.lower() in SERVER_SCHEMES


def redact(uri: str) -> str:
    """``uri`` without its password, for messages and logs."""
    parts = urlsplit(uri)
    if parts.password is None:
        return uri
    netloc = parts.netloc.replace(f":{parts.password}@", ":***@")
    return parts._replace(netloc=netloc).geturl()
