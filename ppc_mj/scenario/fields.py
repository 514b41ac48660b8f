"""The value vocabulary of scenario files: typed fields whose checks give the messages users read (key
path, what is wrong, what to change, "did you mean"), each with the JSON Schema editors use; the
pydantic models of registered parameter dataclasses; YAML reading and ``--set`` overrides.

A check raises ``ScenarioError``; inside a model it carries the path below the field (``at``), and
``validate`` turns every problem pydantic collected into one ScenarioError of ``a.b.3.c: ...`` lines.
"""

from __future__ import annotations

import difflib
import math
import os
import reprlib
import stat
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import MISSING, fields, is_dataclass
from pathlib import Path
from typing import Annotated, Any, ClassVar, TypeVar

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    PlainSerializer,
    PlainValidator,
    Tag,
    ValidationError,
    WithJsonSchema,
    model_validator,
)
from pydantic import create_model as _create_model

from ..errors import ScenarioError
from ..maths.attitude import Array
from ..registry import did_you_mean

M = TypeVar("M", bound=BaseModel)


def fail(path: str, detail: str) -> typing.NoReturn:
    """Raise the ScenarioError ``path: detail`` (``path`` may be '' inside a field: the model adds it)."""
    exc = ScenarioError(f"{path}: {detail}" if path else detail)
    exc.at, exc.detail = path, detail
    raise exc


def kind_of(v: Any) -> str:
    """How a YAML value reads to a user: 'a list', 'a mapping', 'text', ..."""
    return {list: "a list", dict: "a mapping", str: "text", bool: "true/false"}.get(type(v), type(v).__name__)


def choice_hint(v: Any, options: Sequence[str]) -> str:
    """' (did you mean 'X'?)' for the option nearest ``v`` ignoring case, or ''."""
    lower = {o.lower(): o for o in options}
    hint = difflib.get_close_matches(str(v).lower(), list(lower), n=1)
    return f" (did you mean '{lower[hint[0]]}'?)" if hint else ""


def allowed(positive: bool = False, min_: float | None = None, max_: float | None = None) -> str:
    """The allowed range as a user reads it: '(0, 1e+06]', '[0, 10]', '>= 0', '> 0' ..."""
    lo = "(0" if positive and (min_ is None or min_ <= 0.0) else (f"[{min_:g}" if min_ is not None else None)
    if max_ is None:
        return "> 0" if lo == "(0" else (f">= {min_:g}" if lo else "any finite number")
    return f"{lo or '(-inf'}, {max_:g}]"


def is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def join(*parts: Any) -> str:
    """A key path from its non-empty parts: join('a', '', 3) == 'a.3'."""
    return ".".join(str(p) for p in parts if p != "")


# --- checks of one value -------------------------------------------------------------------------------
def number(v: Any, path: str = "", *, positive: bool = False, min_: float | None = None,
           max_: float | None = None) -> float:
    """A finite real number, optionally > 0, >= min_ and <= max_ (the message gives the allowed range)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        tip = ""
        if isinstance(v, str) and is_float(v):  # YAML 1.1 reads 1e-3 (no dot) as text
            tip = f"; write it with a decimal point, e.g. {float(v):.1e}"
        fail(path, f"expected a number, got {kind_of(v)} {short(v)}{tip}")
    v = float(v)
    if not math.isfinite(v):
        fail(path, f"must be a finite number, got {v}")
    span = f" (allowed: {allowed(positive, min_, max_)})" if max_ is not None else ""
    if positive and not v > 0.0:
        fail(path, f"must be positive, got {v:g}{span}")
    return _within(v, path, min_, max_, lambda x: f"{x:g}", span)


def integer(v: Any, path: str = "", *, min_: int | None = None, max_: int | None = None) -> int:
    """A whole number within [min_, max_] (None: unbounded)."""
    if isinstance(v, bool) or not isinstance(v, int):
        fail(path, f"expected a whole number, got {kind_of(v)} {short(v)}")
    return _within(v, path, min_, max_, str)


def _within(v: Any, path: str, min_: Any, max_: Any, text: Any, span: str = "") -> Any:
    """``v`` if min_ <= v <= max_ (None: unbounded), else a ScenarioError; ``text`` formats the numbers."""
    if min_ is not None and v < min_:
        fail(path, f"must be at least {text(min_)}, got {text(v)}{span}")
    if max_ is not None and v > max_:
        fail(path, f"must be at most {text(max_)}, got {text(v)}{span}")
    return v


def choice(v: Any, options: Sequence[str], path: str = "") -> str:
    """One of ``options``, else the nearest ignoring case is suggested."""
    if v not in options:
        fail(path, f"'{v}' is not one of {list(options)}{choice_hint(v, options)}")
    return v


def flag(v: Any, path: str = "") -> bool:
    if not isinstance(v, bool):
        fail(path, f"expected true or false, got {kind_of(v)} {short(v)}")
    return v


def numbers(a: Array, path: str, meta: Mapping[str, Any]) -> Array:
    """``a`` if every entry is within the range ``meta`` declares (``positive``, ``min``, ``max``), else a
    ScenarioError naming the entry by its list indices (``path.2`` or ``path.0.1``)."""
    for index in np.ndindex(a.shape):
        number(float(a[index]), join(path, *index), **ranges(meta))
    return a


def ranges(meta: Mapping[str, Any]) -> dict[str, Any]:
    """The keyword arguments of ``number`` from a dataclass field's metadata."""
    return {"positive": meta.get("positive", False), "min_": meta.get("min"), "max_": meta.get("max")}


def not_numbers(v: Any) -> bool:
    """Whether a nested list holds a string or a boolean."""
    if isinstance(v, list | tuple):
        return any(not_numbers(x) for x in v)
    return isinstance(v, str | bool)


def matrix(v: Any, path: str, shape: tuple[int, ...]) -> Array:
    """A nested list of finite numbers with the given shape."""
    try:
        if not_numbers(v):  # NumPy would read '0' and True as numbers; the file's schema does not
            raise TypeError
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        fail(path, f"expected numbers of shape {list(shape)}, got {short(v)}")
    if a.shape != shape:
        if len(shape) == 2:
            what = f"{a.shape[0]} rows" if a.ndim >= 1 and a.shape[0] != shape[0] else f"shape {list(a.shape)}"
            fail(path, f"expected shape {list(shape)} (one row per spacecraft), got {what}")
        fail(path, f"expected {shape[0]} numbers, got shape {list(a.shape)}")
    if not np.all(np.isfinite(a)):
        fail(path, "contains a non-finite number")
    return a


# --- typed fields: the check above and the JSON Schema of each -------------------------------------------
def checked(check: Callable[[Any], Any], schema: dict[str, Any]) -> Any:
    """The metadata of a typed field: ``check`` validates a value (raising ScenarioError without a key path),
    ``schema`` is its JSON Schema; use as ``Annotated[type, *checked(check, schema)]``. A value is written out
    as it is (a default of ``()`` for a list, a list for a tuple): the check, not the annotation, says what
    a value may be."""
    return (PlainValidator(check), WithJsonSchema(schema), PlainSerializer(_as_is, return_type=Any))


def _as_is(v: Any) -> Any:
    return v


def _range_schema(kind: str, positive: bool = False, min_: float | None = None,
                  max_: float | None = None) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": kind}
    if positive and (min_ is None or min_ <= 0.0):
        schema["exclusiveMinimum"] = 0
    elif min_ is not None:
        schema["minimum"] = min_
    if max_ is not None:
        schema["maximum"] = max_
    return schema


def Number(*, positive: bool = False, min: float | None = None, max: float | None = None) -> Any:
    """A finite real number in the given range (``number``)."""
    kw = {"positive": positive, "min_": min, "max_": max}
    return Annotated[float, *checked(lambda v: number(v, **kw), _range_schema("number", **kw))]


def Integer(*, min: int | None = None, max: int | None = None) -> Any:
    """A whole number in [min, max]."""
    return Annotated[int, *checked(lambda v: integer(v, min_=min, max_=max), _range_schema("integer", False, min, max))]


def Choice(options: Sequence[str]) -> Any:
    """One of ``options`` (a near miss is named)."""
    options = tuple(options)
    return Annotated[str, *checked(lambda v: choice(v, options), {"enum": list(options)})]


Flag = Annotated[bool, *checked(flag, {"type": "boolean"})]


def _vector(length: int | None, meta: Mapping[str, Any]) -> tuple[Callable[[Any], Any], dict[str, Any]]:
    def check(v: Any) -> tuple[float, ...]:
        if length is None and (not isinstance(v, list | tuple) or not v):
            fail("", f"expected a non-empty list of numbers, got {kind_of(v)} {short(v)}")
        a = matrix(v, "", (len(v) if length is None else length,))
        return tuple(float(x) for x in numbers(a, "", meta))

    item = _range_schema("number", **ranges(meta))
    return check, {"type": "array", "items": item, "minItems": length or 1, **({"maxItems": length} if length else {})}


def Vector(length: int | None = None, **meta: Any) -> Any:
    """A list of ``length`` finite numbers (any non-empty length if None), each in the range ``meta``."""
    return Annotated[tuple[float, ...], *checked(*_vector(length, meta))]


def Integers(**meta: Any) -> Any:
    """A non-empty list of whole numbers, each in the range ``meta``."""
    lo, hi = meta.get("min"), meta.get("max")

    def check(v: Any) -> tuple[int, ...]:
        if not isinstance(v, list | tuple) or not v:
            fail("", f"expected a non-empty list of whole numbers, got {kind_of(v)} {short(v)}")
        return tuple(integer(x, min_=lo, max_=hi) for x in v)

    item = _range_schema("integer", False, lo, hi)
    return Annotated[tuple[int, ...], *checked(check, {"type": "array", "items": item, "minItems": 1})]


def OneOrEach(names: Sequence[str] | None = None, **meta: Any) -> Any:
    """One number, or a list of them (one per entry of ``names`` if given), each in the range ``meta``."""
    check_list, list_schema = _vector(len(names) if names else None, meta)

    def check(v: Any) -> float | tuple[float, ...]:
        if not isinstance(v, list | tuple):
            return number(v, **ranges(meta))
        if names and len(v) != len(names):
            fail("", f"expected one number or {len(names)}, one per {list(names)}, got a list of {len(v)}")
        return check_list(v)

    return Annotated[float | tuple[float, ...], *checked(check, {"anyOf": [_range_schema("number", **ranges(meta)),
                                                                          list_schema]})]


def Rows(columns: int | None, one: bool = False) -> Any:
    """A list of rows of ``columns`` numbers (None: of the agents' width, checked later), one row per agent (with
    ``one``, also a single row for every agent): only the structure is read here; the number of rows (the agent
    count), their width and the entries are checked where the scenario is built."""
    row: dict[str, Any] = {"type": "array", "items": {"type": "number"}, "minItems": columns or 1,
                           **({"maxItems": columns} if columns else {})}
    rows = {"type": "array", "items": row, "minItems": 1}
    return Annotated[Any, *checked(lambda v: v, {"anyOf": [row, rows]} if one else rows)]


def tagged(members: Mapping[str, type], key: str = "type") -> Any:
    """One of ``members``, chosen by the value of ``key`` (a leader's ``type``). The tags carry a leading
    '=' so that key paths can leave them out."""
    def tag(v: Any) -> str | None:
        return f"={v[key]}" if isinstance(v, Mapping) and key in v else None

    return Annotated[typing.Union[tuple(Annotated[m, Tag(f"={name}")] for name, m in members.items())],  # noqa: UP007
                     Discriminator(tag)]


# --- sections ----------------------------------------------------------------------------------------------
class _Unknown:
    """A key no field declares, with the hint to show (set before validation, refused by ``_refuse``)."""

    def __init__(self, message: str) -> None:
        self.message = message


def _refuse(v: Any) -> Any:
    if isinstance(v, _Unknown):
        fail("", v.message)
    return v  # a key the section keeps as it is (``unknown_message`` gave None)


def _closed(schema: dict[str, Any], cls: type) -> None:
    schema["additionalProperties"] = cls.open_schema


class Section(BaseModel):
    """A mapping of declared keys; an unknown key is refused with the nearest known one ("did you mean").
    ``unknown`` is the refusal's text."""

    model_config = ConfigDict(extra="allow", frozen=True, json_schema_extra=_closed)
    __pydantic_extra__: dict[str, Annotated[Any, PlainValidator(_refuse)]]
    unknown: ClassVar[str] = "unknown key"
    open_schema: ClassVar[bool] = False  # the JSON Schema's additionalProperties

    @model_validator(mode="before")
    @classmethod
    def _mark_unknown(cls, data: Any) -> Any:
        if data is None:  # a key with nothing under it (every entry commented out): the empty mapping
            return {}
        if not isinstance(data, Mapping):
            return data
        known = list(cls.model_fields)
        out = {}
        for k, v in data.items():
            message = None if k in cls.model_fields else cls.unknown_message(str(k), known)
            out[k] = v if message is None else _Unknown(message)
        return out

    @classmethod
    def unknown_message(cls, key: str, known: list[str]) -> str | None:
        """The refusal of the unknown ``key`` (None: keep it, as ``model_extra``)."""
        return f"{cls.unknown}{did_you_mean(key, known)}"


def section(name: str, doc: str | None, fields_: Mapping[str, tuple[Any, Any]], base: type[M] = Section,
            **namespace: Any) -> type[M]:
    """A Section subclass with the given ``{key: (type, default or ...)}``; ``namespace`` sets class
    attributes (e.g. ``unknown``)."""
    model = _create_model(name, __base__=base, __doc__=doc, **fields_)
    for k, v in namespace.items():
        setattr(model, k, v)
    return model


# --- models of parameter dataclasses (leaders, hardware, gains) ------------------------------------------
_MODELS: dict[tuple[type, tuple[str, ...] | None], type[Section]] = {}


def params_model(cls: type, per_parameter: tuple[str, ...] | None = None) -> type[Section]:
    """The model of the frozen dataclass ``cls``: one key per field, its default where absent. Field
    types: float, int, str, bool, ``tuple[float, ...]`` (fixed length when written out, e.g.
    ``tuple[float, float, float]``), ``tuple[int, ...]`` (a non-empty list of whole numbers), ``float |
    tuple[float, ...]`` (one number, or one per entry of
    ``per_parameter``) and ``tuple[SomeDataclass, ...]`` (a non-empty list of mappings). ``metadata`` may
    hold ``positive``, ``min``, ``max`` (the allowed range, of every entry of a tuple), ``choices`` and
    ``doc`` (the key's description)."""
    key = (cls, per_parameter)
    if key not in _MODELS:
        hints = typing.get_type_hints(cls)
        spec = {f.name: (_annotation(hints[f.name], f.metadata, f"{cls.__name__}.{f.name}", per_parameter),
                         Field(... if f.default is MISSING else f.default, description=f.metadata.get("doc")))
                for f in fields(cls)}
        model = section(cls.__name__, cls.__doc__, spec)
        model.params = cls
        _MODELS[key] = model
    return _MODELS[key]


def _annotation(tp: Any, meta: Mapping[str, Any], where: str, per_parameter: tuple[str, ...] | None) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is float:
        return Number(positive=meta.get("positive", False), min=meta.get("min"), max=meta.get("max"))
    if tp is int:
        return Integer(min=meta.get("min"), max=meta.get("max"))
    if tp is bool:
        return Flag
    if tp is str:
        return Choice(meta["choices"]) if "choices" in meta else Annotated[str, *checked(str, {"type": "string"})]
    if origin in (typing.Union, types.UnionType) and float in args:  # one number, or one per entry
        return OneOrEach(per_parameter, **meta)
    if origin is tuple and args and is_dataclass(args[0]):
        keys = [f.name for f in fields(args[0])]

        def items(v: Any) -> Any:
            if not isinstance(v, list) or not v:
                fail("", f"expected a non-empty list of mappings with keys {keys}")
            return v

        return Annotated[tuple[params_model(args[0]), ...], BeforeValidator(items), Field(min_length=1)]
    if origin is tuple and args[0] is int:
        return Integers(**meta)
    if origin is tuple:
        return Vector(None if args[-1] is Ellipsis else len(args), **meta)
    raise TypeError(f"{where}: no scenario field for the type {tp!r}")


def to_params(model: Section) -> Any:
    """The parameters dataclass a ``params_model`` instance stands for."""
    return model.params(**{f.name: _param(getattr(model, f.name)) for f in fields(model.params)})


def _param(v: Any) -> Any:
    return tuple(to_params(x) for x in v) if isinstance(v, tuple) and v and isinstance(v[0], Section) else v


# --- validation: every problem pydantic found, as key-path lines ---------------------------------------------
def validate(model: type[M], data: Any, path: str = "", source: str = "") -> M:
    """``model`` from ``data`` (the mapping at key path ``path``), or one ScenarioError listing every
    problem, one line each, as ``a.b.3.c: what to change`` (``source``, e.g. the file, before each)."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        problems = list(dict.fromkeys(f"{source}: " * bool(source) + _problem(path, e)
                                      for e in exc.errors(include_url=False)))
    raise ScenarioError("\n".join(problems)) from None


def _problem(root: str, error: Mapping[str, Any]) -> str:
    """One pydantic error as ``path: message`` in this package's words."""
    loc = [p for p in error["loc"] if not (isinstance(p, str) and p.startswith("="))]  # no union tags
    kind, given, ctx = error["type"], error.get("input"), error.get("ctx", {})
    path = join(root, *loc)
    path = path if path.isprintable() else repr(path)[1:-1]  # a key of control characters stays on one line
    if kind == "value_error":
        exc = ctx["error"]
        return f"{join(path, getattr(exc, 'at', ''))}: {getattr(exc, 'detail', str(exc))}"
    if kind == "missing":
        return f"{path}: required key is missing"
    if kind == "union_tag_not_found" and given is None:
        return f"{join(path, 'type')}: required key is missing"
    if kind in ("model_attributes_type", "model_type", "dict_type") or (
            kind == "union_tag_not_found" and not isinstance(given, Mapping)):
        return f"{path or 'scenario'}: expected a mapping of keys, got {kind_of(given)}"
    if kind == "union_tag_invalid":
        tags = [t.strip().strip("'").lstrip("=") for t in ctx["expected_tags"].split(",")]
        tag = ctx["tag"].lstrip("=")
        return f"{join(path, 'type')}: '{tag}' is not one of {tags}{choice_hint(tag, tags)}"
    if kind == "union_tag_not_found":
        return f"{join(path, 'type')}: required key is missing"
    if kind in ("tuple_type", "list_type", "too_short"):
        return f"{path}: expected a non-empty list, got {kind_of(given)} {short(given)}"
    return f"{path}: {error['msg']}"


# --- YAML and --set ---------------------------------------------------------------------------------------
MAX_FILE_BYTES = 4 * 2**20  # a scenario, a sweep or a baseline is a few kB; the cap is read before parsing
MAX_DEPTH = 64  # mappings and lists nested deeper than this are refused before they are built
NESTED = f"nested more than {MAX_DEPTH} levels deep; a scenario is a few levels of mappings and lists"
MAX_VALUES = 100_000  # values a file holds once its aliases are expanded (an alias bomb holds 10**9); a scenario
# holds a few thousand, and building 100,000 takes about a second (a file of 4 MB of numbers took 8 s)
MAX_INT_DIGITS = 400  # a longer integer is out of every range, and Python refuses to convert 4300 digits
_CYAML = hasattr(yaml, "CSafeLoader")  # the C parser: a 4 MB file in under a second, not minutes
_Loader: Any = yaml.CSafeLoader if _CYAML else yaml.SafeLoader
_short = reprlib.Repr()
_short.maxstring = _short.maxother = 80
_short.maxlist = _short.maxdict = 6
_short.maxlevel = 3


def short(value: Any) -> str:
    """``repr(value)`` cut to a line: a value in a message never expands (an alias bomb, a 1 MB name)."""
    return _short.repr(value)


def read_text(path: str | Path, what: str = "scenario file") -> str:
    """The text of a file the package reads (a scenario, a sweep, a baseline), or a ScenarioError naming the
    file: one that is not a regular file (a FIFO, a device, a folder) is refused without being opened,
    one larger than MAX_FILE_BYTES before it is read, bytes that are not UTF-8 text with their offset."""
    path = Path(path)
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "not a regular file")
            raise ScenarioError(f"{path}: is {kind}, not a {what}; give the path of a YAML file")
        if st.st_size > MAX_FILE_BYTES:
            raise ScenarioError(f"{path}: {st.st_size} bytes; a {what} is at most {MAX_FILE_BYTES} bytes "
                                "(is this the right file?)")
        with open(path, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the {what} ({exc.strerror})") from None
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError(f"{path}: more than {MAX_FILE_BYTES} bytes; a {what} is at most that")
    return decode(data, str(path), what)


def decode(data: bytes, source: str, what: str = "scenario file") -> str:
    """UTF-8 text (a byte-order mark allowed), or a ScenarioError with the offset of the first bad byte."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise ScenarioError(f"{source}: the file is UTF-16 text; save it as UTF-8")
    nul = data.find(b"\x00")
    if nul >= 0:
        raise ScenarioError(f"{source}: byte offset {nul}: a NUL byte; this is a binary file, not a {what}")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{source}: byte offset {exc.start}: byte 0x{data[exc.start]:02x} is not UTF-8 text; "
                            f"a {what} is UTF-8") from None


def _where(node: yaml.Node) -> str:
    return f"line {node.start_mark.line + 1}, column {node.start_mark.column + 1}"


class _Strict(_Loader):  # type: ignore[misc, valid-type]
    """The safe YAML loader refusing a key given twice and integers longer than MAX_INT_DIGITS."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.setdefault(key, key_node)
            except TypeError:
                continue  # an unhashable key: the constructor reports it
            if first is not key_node:
                raise ScenarioError(f"key {short(key)} is given twice: at {_where(first)} and at {_where(key_node)}; "
                                    "keep one")
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        digits = sum(c.isdigit() for c in node.value)
        if digits > MAX_INT_DIGITS:
            raise ScenarioError(f"{_where(node)}: an integer of {digits} digits is out of range (every number "
                                f"of a scenario has at most {MAX_INT_DIGITS} digits)")
        return super().construct_yaml_int(node)


_Strict.add_constructor("tag:yaml.org,2002:int", _Strict.construct_yaml_int)


def _check_shape(text: str) -> None:
    """Refuse nesting deeper than MAX_DEPTH and aliases that expand into more than MAX_VALUES values, from
    the parser's events (before any object is built, so neither recursion nor memory can run away)."""
    depth, stack, anchors, total = 0, [], {}, 0  # stack: (anchor, values so far) of each open collection
    aliased = False
    for event in yaml.parse(text, Loader=_Loader):
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > MAX_DEPTH:
                raise ScenarioError(f"line {event.start_mark.line + 1}: {NESTED}")
            stack.append((event.anchor, total))
            total += 1
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1
            anchor, start = stack.pop()
            if anchor is not None:
                anchors[anchor] = total - start
        elif isinstance(event, yaml.ScalarEvent | yaml.AliasEvent):
            size = anchors.get(event.anchor, 1) if isinstance(event, yaml.AliasEvent) else 1
            if isinstance(event, yaml.ScalarEvent) and event.anchor is not None:
                anchors[event.anchor] = 1
            total += size
            aliased |= isinstance(event, yaml.AliasEvent)
            if total > MAX_VALUES and aliased:
                raise ScenarioError(f"line {event.start_mark.line + 1}: the aliases (*name) expand into more than "
                                    f"{MAX_VALUES} values; write the values out or use fewer aliases")
            if total > MAX_VALUES:
                raise ScenarioError(f"line {event.start_mark.line + 1}: more than {MAX_VALUES} values; a scenario "
                                    "holds a few thousand (is this the right file?)")


def parse_yaml(text: str, source: str, value: bool = False) -> Any:
    """The YAML document of a file (refused if empty) or, with ``value``, of one value (``--set``; null allowed)."""
    if len(text) > MAX_FILE_BYTES:
        raise ScenarioError(f"{source}: more than {MAX_FILE_BYTES} characters; a scenario is at most that")
    bad = next((k for k, c in enumerate(text) if "\ud800" <= c <= "\udfff"), None) if not text.isascii() else None
    if bad is not None:  # a command line's bytes that are not UTF-8 arrive as lone surrogates
        raise ScenarioError(f"{source}: character {bad} is not UTF-8 text (a byte 0x{ord(text[bad]) & 0xff:02x}?); "
                            "write the value in UTF-8")
    try:
        _check_shape(text)
        data = yaml.load(text, Loader=_Strict)  # a SafeLoader's subclass
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc)
        if mark is not None and "nesting depth" in problem:  # libyaml >= 0.2.6 has a depth limit of its own
            raise ScenarioError(f"{source}: line {mark.line + 1}: {NESTED}") from None
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ScenarioError(f"{source}: YAML syntax error{where}: {short(problem)[1:-1]}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: nested too deep; a scenario is a few levels of mappings and lists") from None
    except (ValueError, TypeError, OverflowError, KeyError, IndexError, AttributeError) as exc:  # !!int x, !!bool x
        raise ScenarioError(f"{source}: a tagged value cannot be read ({short(str(exc))[1:-1]}); remove the "
                            "!!tag or give a value of its type") from None
    if data is None and not value:
        raise ScenarioError(f"{source}: the file is empty; a scenario needs at least name, duration, "
                            "spacecraft, leader, graph and controller")
    return data


def cut(text: str, width: int = 80) -> str:
    """A command-line text as it starts a message: on one line (control characters escaped), cut to ``width``."""
    text = text if text.isprintable() else repr(text)[1:-1]
    return text if len(text) <= width else f"{text[:width - 3]}..."


def set_path(raw: dict, assignment: str) -> None:
    """Apply one ``key.path=value`` override (value parsed as YAML) to a raw scenario mapping. A scenario's
    controller.gains and controller.backend are those of the controller.type beside them: an override that
    changes the type starts the new one from its own defaults (gains set after it apply on top), as compare,
    sweep --controllers and check-controller do."""
    if "=" not in assignment:
        raise ScenarioError(f"--set {cut(assignment)}: expected key.path=value")
    path, value = assignment.split("=", 1)
    keys = path.strip().split(".")
    if not path.strip().isprintable():
        raise ScenarioError(f"--set {cut(assignment)}: the key path has control characters; write key.path=value")
    if not all(k.strip() for k in keys):
        raise ScenarioError(f"--set {cut(assignment)}: the key path {short(path.strip())} has an empty part; "
                            "write key.path=value, e.g. controller.gains.kp=2.0")
    node: Any = raw
    for k in keys[:-1]:
        key = _step(node, k, path)
        if not (_holds(node, key) and isinstance(node[key], dict | list)):
            node[key] = {}
        node = node[key]
    last = _step(node, keys[-1], path)
    parsed = parse_yaml(value, f"--set {cut(path.strip())}", value=True) if value.strip() else None
    if isinstance(parsed, str) and is_float(parsed):  # YAML 1.1 reads 1e-5 as text; a number is meant
        parsed = float(parsed)
    if keys == ["controller", "type"] and isinstance(node, dict) and node.get("type") != parsed:
        node.pop("gains", None)
        node.pop("backend", None)
    node[last] = parsed


def _step(node: dict | list, k: str, path: str) -> Any:
    """The key of ``node`` that ``k`` names: an index of a list, an agent number, else the text."""
    if isinstance(node, list):
        if not (k.isascii() and k.isdigit() and int(k) < len(node)):
            raise ScenarioError(f"--set {cut(path)}: {short(k)} is not an index of the list there (0..{len(node) - 1})")
        return int(k)
    return int(k) if k.isascii() and k.isdigit() and int(k) in node else k


def _holds(node: dict | list, key: Any) -> bool:
    return key in node if isinstance(node, dict) else True
