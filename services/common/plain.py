"""Plain data for JSON: what ``metrics.json``, the services' summaries and the configuration dumps hold.

``plain(v)``: dataclasses become dicts of their fields, mappings dicts with string keys, tuples and
lists lists, numpy scalars and arrays Python numbers and lists; anything else JSON has no type for
becomes its ``repr``. Non-finite floats stay as they are: ``json.dumps`` writes them as ``NaN`` and
``Infinity``, which Python's reader (and pandas') reads back.
"""

from __future__ import annotations

import dataclasses

import numpy as np

_JSON_SCALARS = (str, int, float, bool, type(None))


def plain(v):
    if isinstance(v, _JSON_SCALARS):
        return v
    if isinstance(v, dict):
        return {str(k): plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return repr(v)
