"""On-disk cache of certified funnels, keyed by a hash of the plan, the model and the options."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from wip_tvlqr.roa.funnel import Funnel
from wip_tvlqr.roa.options import RoaOptions

CACHE_VERSION = "roa-v1"


def cache_dir(directory: str | Path | None = None) -> Path:
    """Cache directory: argument, else ``$WIP_WBC_CACHE/roa``, else ``~/.cache/wip_wbc/roa``."""
    if directory is not None:
        return Path(directory)
    env = os.environ.get("WIP_WBC_CACHE")
    base = Path(env) if env else Path.home() / ".cache" / "wip_wbc"
    return base / "roa"


def plan_hash(*arrays: ArrayLike, meta: dict[str, Any] | None = None) -> str:
    """SHA-256 (hex, 16 chars) of arrays (dtype, shape, bytes) and a JSON-able dict."""
    h = hashlib.sha256(CACHE_VERSION.encode())
    for a in arrays:
        arr = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    h.update(json.dumps(meta or {}, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def cached_funnel(
    compute: Callable[[], Funnel],
    key_arrays: Sequence[ArrayLike],
    key_meta: dict[str, Any],
    directory: str | Path | None = None,
) -> tuple[Funnel, bool]:
    """Load a funnel from ``<cache>/<hash>.npz`` or compute and store it.

    Args:
        compute: builds the funnel on a miss.
        key_arrays: arrays identifying the plan (t, X0, u0, K, S, ...).
        key_meta: model parameters, costs Q/R/Qf, RoaOptions (as dicts), anything else.
        directory: cache directory (see :func:`cache_dir`).

    Returns:
        ``(funnel, hit)``.
    """
    d = cache_dir(directory)
    path = d / f"{plan_hash(*key_arrays, meta=key_meta)}.npz"
    if path.exists():
        return Funnel.from_npz(path), True
    funnel = compute()
    d.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    funnel.to_npz(tmp)
    tmp.replace(path)
    return funnel, False


def options_meta(options: RoaOptions) -> dict[str, Any]:
    """RoaOptions as a JSON-able dict (for cache keys)."""
    return asdict(options)
