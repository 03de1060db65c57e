"""A number in a config is a number and a flag is a flag: a boolean and quoted text are
refused where a schema field wants a number, and text or a number where it wants ``true`` or
``false``, instead of pydantic's lax reading (``true`` as 1.0, ``"1.0"`` parsed, ``"yes"`` or 1
as True).  :class:`NumbersAreNumbers` is the base of every schema's models (config sections,
simulation settings, controller parameters); a field that also takes text (a reference
expression) or a boolean keeps taking it."""

from __future__ import annotations

import functools
import types
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ConfigDict, model_validator
from pydantic_core import PydanticCustomError

#: an option of a union that does not take the value at all (another option may)
_OTHER = object()


def _why_not(annotation: Any, value: Any) -> str | object | None:
    """None when ``value`` may go to pydantic as ``annotation``; the entry and the reason
    (``"[0]: is true, ..."``) when it is a boolean or text where only a number fits; _OTHER
    when this type does not take it."""
    origin = get_origin(annotation)
    if origin is Annotated:
        return _why_not(get_args(annotation)[0], value)
    if origin in (Union, types.UnionType):
        reasons = [_why_not(option, value) for option in get_args(annotation)]
        if any(r is None for r in reasons):
            return None
        said = [r for r in reasons if r is not _OTHER]
        return said[0] if said else _OTHER
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            return _OTHER
        args = [a for a in get_args(annotation) if a is not Ellipsis] or [Any]
        for i, item in enumerate(value):
            reason = _why_not(args[min(i, len(args) - 1)], item)
            if reason is _OTHER:
                return _OTHER
            if reason is not None:
                return f"[{i}]{reason}"
        return None
    if origin is dict:
        if not isinstance(value, dict):
            return _OTHER
        args = get_args(annotation) or (Any, Any)
        for key, item in value.items():
            reason = _why_not(args[1], item)
            if reason is _OTHER:
                return _OTHER
            if reason is not None:
                return f".{key!s}{reason}"
        return None
    if origin is Literal:
        return None if value in get_args(annotation) else _OTHER
    if annotation in (float, int):
        if isinstance(value, bool):
            return f": is {str(value).lower()}, a boolean; give a number"
        if isinstance(value, str):
            return f": is text ({value!r}); give a number, without quotes"
        return None if isinstance(value, (int, float)) else _OTHER
    if annotation is str:
        return None if isinstance(value, str) else _OTHER
    if annotation is bool:               # true or false only (pydantic would take 1, "yes")
        if isinstance(value, bool):
            return None
        if isinstance(value, str):
            return f": is text ({value!r}); give true or false, without quotes"
        return f": is {value!r}; give true or false" if isinstance(value, (int, float)) \
            else _OTHER
    if annotation is type(None):
        return None if value is None else _OTHER
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return None if isinstance(value, (dict, annotation)) else _OTHER
    return None                          # anything else: pydantic's own rules


def _plain(value: Any) -> bool:
    """A number (not a boolean), None, or a list of such: acceptable wherever it goes (a
    campaign validates a config per sample, so this check comes first)."""
    kind = type(value)
    if kind is float or kind is int or value is None:
        return True
    return kind is list and all(type(v) is float or type(v) is int for v in value)


@functools.cache
def _flag_fields(cls: type[BaseModel]) -> frozenset[str]:
    """The fields of ``cls`` that take a boolean (a number there is refused too)."""
    def takes_bool(annotation: Any) -> bool:
        if annotation is bool:
            return True
        return any(takes_bool(a) for a in get_args(annotation))

    return frozenset(name for name, f in cls.model_fields.items() if takes_bool(f.annotation))


class NumbersAreNumbers(BaseModel):
    """A model whose number fields refuse booleans and text (the message names the entry).

    Its schema is built when it first validates (``defer_build``), not when its class is
    defined: a model used only inside another (the config's sections inside
    :class:`~udetask.config.Config`) is then built once, as part of it, not twice (about 40 ms
    of every command's start-up)."""

    model_config = ConfigDict(defer_build=True)

    @model_validator(mode="before")
    @classmethod
    def _numbers_are_numbers(cls, data: Any) -> Any:
        if isinstance(data, dict):
            flags = _flag_fields(cls)
            for name, value in data.items():
                if _plain(value) and name not in flags:   # numbers where numbers go (fast)
                    continue
                field = cls.model_fields.get(name) if isinstance(name, str) else None
                reason = None if field is None else _why_not(field.annotation, value)
                if isinstance(reason, str):   # "[0]: is true, ...": the entry, then why
                    where, why = reason.split(": ", 1)
                    raise PydanticCustomError("number", "{why}",
                                              {"where": f"{name}{where}", "why": why})
        return data
