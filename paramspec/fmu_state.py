"""FMU states as data: a versioned JSON document that names its slave, never pickle.

A serialized FMU state travels as a file between tools and people, so reading one must
never run code: the document holds numbers, text, flags, lists and, for the model and
law objects a slave evolves, the name of an allowed class with its parameters and its
data attributes. Reading it rebuilds each object from its parameters (the class's own
constructor, which validates them) and sets the data attributes, each checked against
the type (and a list's length) the rebuilt object holds. Anything else is refused with
:class:`StateError` naming what is wrong. The FMU's shim adds the GUID and the format's
version around this document (``cosim/fmi/shim/fmu_shim.c``).

Encoding, recursively: ``None``, booleans, integers, strings and finite floats as JSON
(floats as their shortest round-trip text: the state comes back bit for bit); a
non-finite float as ``{"$float": "inf" | "-inf" | "nan"}``; a list as a JSON array; a
tuple as ``{"$tuple": [...]}``; a dict with string keys as ``{"$dict": {...}}``; a
frozen dataclass of :data:`ALLOWED` as ``{"$data": NAME, "fields": {...}}``; another
object of :data:`ALLOWED` as ``{"$object": NAME, "params": ..., "attrs": {...}}`` (its
attributes that are not callables: bound methods and the like are rebuilt by the
constructor).
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

from paramspec import RovError

__all__ = ["ALLOWED", "FORMAT", "StateError", "allow", "check_like", "decode", "encode"]

#: The document's format; a document of another one is refused.
FORMAT = 1
#: Class name -> class of the objects a state may hold (the slaves register theirs).
ALLOWED: dict[str, type] = {}
#: Largest document read (bytes): far above any of ours (a few kB), below any harm.
MAX_BYTES = 1 << 24
_DEPTH = 20


class StateError(RovError, ValueError):
    """An FMU state that cannot be written or read: the message says what and where."""


def allow(*classes: type) -> None:
    """Let states hold objects of ``classes`` (each a frozen dataclass, or a class built
    as ``cls(params)`` from a dataclass of parameters held as ``params``)."""
    for cls in classes:
        ALLOWED[cls.__name__] = cls


def _attrs(obj: Any) -> dict[str, Any]:
    out = dict(vars(obj)) if hasattr(obj, "__dict__") else {}
    for klass in type(obj).__mro__:
        for name in getattr(klass, "__slots__", ()):
            if hasattr(obj, name):
                out[name] = getattr(obj, name)
    return out


def _data_attrs(obj: Any) -> dict[str, Any]:
    """The attributes a state carries: not ``params``, not callables."""
    return {k: v for k, v in _attrs(obj).items() if k != "params" and not callable(v)}


def _enc(value: Any, where: str, depth: int = 0) -> Any:
    if depth > _DEPTH:
        raise StateError(f"{where} nests too deep")
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else {"$float": repr(value)}
    if isinstance(value, list):
        return [_enc(v, f"{where}[{i}]", depth + 1) for i, v in enumerate(value)]
    if isinstance(value, tuple):
        return {"$tuple": [_enc(v, f"{where}[{i}]", depth + 1) for i, v in enumerate(value)]}
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise StateError(f"{where} has keys that are not text")
        return {"$dict": {k: _enc(v, f"{where}.{k}", depth + 1) for k, v in value.items()}}
    name = type(value).__name__
    if ALLOWED.get(name) is not type(value):
        raise StateError(f"{where} holds a {type(value).__module__}.{name}, which an FMU "
                         "state cannot carry")
    if dataclasses.is_dataclass(value):
        return {"$data": name, "fields": {f.name: _enc(getattr(value, f.name), f"{where}.{f.name}",
                                                        depth + 1)
                                          for f in dataclasses.fields(value)}}
    return {"$object": name, "params": _enc(value.params, f"{where}.params", depth + 1),
            "attrs": {k: _enc(v, f"{where}.{k}", depth + 1)
                      for k, v in sorted(_data_attrs(value).items())}}


def check_like(value: Any, reference: Any, where: str) -> None:
    """Raise :class:`StateError` (naming ``where``) unless ``value`` has ``reference``'s
    type (``None`` on either side allowed: an attribute unset before initialization; an
    integer where a float is), and a list or tuple its length and items' types."""
    if value is None or reference is None:
        return
    if type(value) is not type(reference) and not (
            isinstance(reference, float) and type(value) is int and not isinstance(value, bool)):
        raise StateError(f"{where} is a {type(value).__name__}, not a "
                         f"{type(reference).__name__}")
    if isinstance(reference, list | tuple):
        if len(value) != len(reference):
            raise StateError(f"{where} has {len(value)} items, not {len(reference)}")
        for i, (v, r) in enumerate(zip(value, reference, strict=True)):
            check_like(v, r, f"{where}[{i}]")


def _dec(doc: Any, where: str, depth: int = 0) -> Any:
    if depth > _DEPTH:
        raise StateError(f"{where} nests too deep")
    if doc is None or isinstance(doc, bool | int | float | str):
        return doc
    if isinstance(doc, list):
        return [_dec(v, f"{where}[{i}]", depth + 1) for i, v in enumerate(doc)]
    if not isinstance(doc, dict) or len(doc) not in (1, 2, 3):
        raise StateError(f"{where} is not a value this format writes")
    if set(doc) == {"$float"}:
        if doc["$float"] not in ("inf", "-inf", "nan"):
            raise StateError(f"{where} is not a float")
        return float(doc["$float"])
    if set(doc) == {"$tuple"} and isinstance(doc["$tuple"], list):
        return tuple(_dec(v, f"{where}[{i}]", depth + 1) for i, v in enumerate(doc["$tuple"]))
    if set(doc) == {"$dict"} and isinstance(doc["$dict"], dict):
        return {k: _dec(v, f"{where}.{k}", depth + 1) for k, v in doc["$dict"].items()}
    if set(doc) == {"$data", "fields"}:
        cls = _allowed(doc["$data"], where)
        fields = doc["fields"]
        names = [f.name for f in dataclasses.fields(cls)]
        if not isinstance(fields, dict) or sorted(fields) != sorted(names):
            raise StateError(f"{where}: the fields of {cls.__name__} are {names}")
        try:
            obj = cls(**{k: _dec(v, f"{where}.{k}", depth + 1) for k, v in fields.items()})
            if hasattr(obj, "validate"):
                obj.validate()
        except (TypeError, ValueError) as exc:
            raise StateError(f"{where}: {exc}") from None
        for f in dataclasses.fields(cls):  # the values as the defaults' types
            check_like(getattr(obj, f.name), f.default if f.default is not dataclasses.MISSING
                  else None, f"{where}.{f.name}")
        return obj
    if set(doc) == {"$object", "params", "attrs"}:
        cls = _allowed(doc["$object"], where)
        params = _dec(doc["params"], f"{where}.params", depth + 1)
        try:
            obj = cls(params)
        except (TypeError, ValueError, RovError) as exc:
            raise StateError(f"{where}: {cls.__name__} cannot be rebuilt ({exc})") from None
        fresh = _data_attrs(obj)
        attrs = doc["attrs"]
        if not isinstance(attrs, dict) or sorted(attrs) != sorted(fresh):
            missing = sorted(set(fresh) - set(attrs if isinstance(attrs, dict) else ()))
            raise StateError(f"{where}: the attributes of {cls.__name__} do not match "
                             f"(missing {missing})")
        values = {k: _dec(v, f"{where}.{k}", depth + 1) for k, v in attrs.items()}
        for k, v in values.items():
            check_like(v, fresh[k], f"{where}.{k}")
        for k, v in values.items():
            setattr(obj, k, float(v) if isinstance(fresh[k], float) and type(v) is int else v)
        return obj
    raise StateError(f"{where} is not a value this format writes")


def _allowed(name: Any, where: str) -> type:
    cls = ALLOWED.get(name) if isinstance(name, str) else None
    if cls is None:
        raise StateError(f"{where} names a class {name!r} that an FMU state may not hold")
    return cls


def encode(slave: str, state: dict[str, Any]) -> bytes:
    """The document of the state ``state`` (attribute -> value) of slave class ``slave``.

    Raises
    ------
    StateError
        If a value is not one the format carries.
    """
    body = {"format": FORMAT, "slave": slave,
            "state": {k: _enc(v, k) for k, v in sorted(state.items())}}
    return json.dumps(body, allow_nan=False, separators=(",", ":")).encode()


def decode(slave: str, data: bytes) -> dict[str, Any]:
    """The state (attribute -> value) in the document ``data``, which must be a state of
    slave class ``slave`` in this format.

    Raises
    ------
    StateError
        Naming what is wrong, for anything else.
    """
    if not isinstance(data, bytes | bytearray) or not data:
        raise StateError("the state is empty")
    if len(data) > MAX_BYTES:
        raise StateError(f"the state's {len(data)} bytes exceed the {MAX_BYTES} a state may have")
    try:
        body = json.loads(bytes(data).decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise StateError(f"the state is not this format's document ({exc})") from None
    if not isinstance(body, dict) or set(body) != {"format", "slave", "state"}:
        raise StateError("the state is not this format's document (its top level)")
    if body["format"] != FORMAT:
        raise StateError(f"the state's format {body['format']!r} is not {FORMAT}")
    if body["slave"] != slave:
        raise StateError(f"the state is a {body['slave']!r} slave's, not a {slave!r}'s")
    if not isinstance(body["state"], dict):
        raise StateError("the state's attributes are not a table")
    return {k: _dec(v, k) for k, v in body["state"].items()}
