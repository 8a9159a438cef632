"""Per-station records of a bag that holds several wheel stations (an axle: ``/rbt/left``, ``/rbt/right``).

A bag's custom metadata is one flat string map. A record that belongs to one station is stored
under the key suffixed with the station's namespace in brackets, ``KEY[NAMESPACE]``, e.g.
``rbt.cell_yaml[/rbt/left]``; an unsuffixed key holds what every station shares. A reader of one
station takes the station's key when there is one, else the shared key
(:func:`station_metadata`). Single-station bags keep the plain keys.
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["station_key", "station_metadata"]


def station_key(key: str, namespace: str) -> str:
    """``KEY[NAMESPACE]``: the custom-metadata key of ``key`` for the station ``namespace``."""
    return f"{key}[{namespace.rstrip('/') or '/'}]"


def station_metadata(custom: Mapping[str, str], namespace: str) -> dict[str, str]:
    """The custom metadata as one station sees it: every shared key, overridden by the station's own
    ``KEY[NAMESPACE]`` entries (given under the plain key); other stations' entries are left out."""
    suffix = f"[{namespace.rstrip('/') or '/'}]"
    out = {k: v for k, v in custom.items() if not (k.endswith("]") and "[" in k)}
    for k, v in custom.items():
        if k.endswith(suffix):
            out[k[: -len(suffix)]] = v
    return out
