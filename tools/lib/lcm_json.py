"""LCM messages as JSON, for MCAP files (tools/lcm2mcap) and Foxglove (pendulum-web): a message's
type found by the fingerprint it starts with (so any channel of any name decodes), decoded by the
generated Python type, and turned into the JSON form of its schema (lcm_schema.py, made from
lcmtypes/*.lcm at build time) by walking the generated type's own field list.

Nothing here names a field: a new field in a .lcm file is in the JSON at the next build.
"""
import base64
import glob
import json
import math
import os

import pendulum

SCHEMA_DIR_ENV = "PENDULUM_SCHEMA_DIR"


def _types():
    """{packed fingerprint: class} of every generated type of the `pendulum` package."""
    out = {}
    for v in vars(pendulum).values():
        if isinstance(v, type) and hasattr(v, "_get_packed_fingerprint"):
            out[v._get_packed_fingerprint()] = v
    return out


TYPES = _types()


def type_of(data):
    """The generated class whose fingerprint `data` starts with, or None."""
    return TYPES.get(bytes(data[:8]))


def full_name(cls):
    return f"{cls.__module__.split('.')[0]}.{cls.__name__}"


def schema_dir():
    """Where the build put the schemas: $PENDULUM_SCHEMA_DIR, else beside the generated module
    (build/python/pendulum -> build/share/pendulum/jsonschema; installed,
    /usr/share/pendulum/python/pendulum -> /usr/share/pendulum/jsonschema)."""
    if os.environ.get(SCHEMA_DIR_ENV):
        return os.environ[SCHEMA_DIR_ENV]
    pkg = os.path.dirname(os.path.abspath(pendulum.__file__))
    for d in (os.path.join(pkg, "..", "..", "share", "pendulum", "jsonschema"),
              os.path.join(pkg, "..", "..", "jsonschema")):
        if glob.glob(os.path.join(d, "*.json")):
            return os.path.normpath(d)
    raise FileNotFoundError("no JSON schemas of the LCM types next to %s (build the project: "
                            "lcmtypes/ makes them)" % pkg)


def load_schemas(directory=None):
    """{full type name: schema dict} of every schema the build made."""
    d = directory or schema_dir()
    out = {}
    for path in sorted(glob.glob(os.path.join(d, "*.json"))):
        with open(path) as fh:
            s = json.load(fh)
        out[s["title"]] = s
    return out


def _value(v, typename, nonfinite):
    if typename == "byte" and isinstance(v, (bytes, bytearray)):
        return base64.b64encode(bytes(v)).decode("ascii")
    if isinstance(v, (list, tuple)):
        return [_value(x, typename, nonfinite) for x in v]
    if isinstance(v, float):
        if math.isfinite(v):
            return v
        nonfinite[0] += 1
        return None
    if hasattr(v, "__slots__") and hasattr(v, "__typenames__"):
        return to_dict(v, nonfinite)
    return v


def to_dict(msg, nonfinite=None):
    """The JSON form of a decoded message. Not finite numbers become null (JSON has none);
    `nonfinite`, a one-element list, counts them."""
    nf = nonfinite if nonfinite is not None else [0]
    return {name: _value(getattr(msg, name), typename, nf)
            for name, typename in zip(msg.__slots__, msg.__typenames__)}


def decode(data, nonfinite=None):
    """(class, JSON dict) of an encoded message, or (None, None) when its type is unknown or
    it does not decode (`nonfinite` as for to_dict)."""
    cls = type_of(data)
    if cls is None:
        return None, None
    try:
        return cls, to_dict(cls.decode(data), nonfinite)
    except Exception:  # truncated or corrupt: struct.error, ValueError, UnicodeDecodeError
        return None, None
