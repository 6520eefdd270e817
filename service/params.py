"""One rule for the values of query, path and form parameters: the JSON text of the declared type.

A JSON body cannot send ``"640"`` for an integer or ``640.0`` for a count (the request models
take JSON numbers and booleans strictly: ``shadowgt.request.Number``, ``Count``, ``Flag``), but a
query, path or form value arrives as text, and pydantic's lax parsing reads far more than the
API documents: ``4_5`` as 45, ``1.0`` as frame 1, ``yes``, ``on`` and ``1`` as true. Here each
such value must be written as JSON writes a value of its type:

* an integer: ``-?(0|[1-9][0-9]*)`` (``3``, ``-1``; not ``3.0``, ``1e3``, ``+3``, ``03``, ``3_0``);
* a number: JSON's number grammar (``45``, ``-3.5``, ``1e-3``; not ``4_5``, `` 45``, ``.5``,
  ``NaN``, ``inf``), and finite;
* a boolean: ``true`` or ``false`` (not ``yes``, ``on``, ``1`` or ``True``).

:func:`strict_parameters` applies it to every route, as an app dependency: it reads the types the
route declares (so a new route is covered without a word) and answers FastAPI's 422 naming the
parameter (``loc`` ``["query", name]``, ``["path", name]`` or ``["body", name]`` for a form field).
"""

from __future__ import annotations

import math
import re
import types
import typing
from dataclasses import dataclass

from fastapi import Request, params
from fastapi.exceptions import RequestValidationError

from service.auth import caller

INTEGER = re.compile(r"-?(?:0|[1-9][0-9]*)")
NUMBER = re.compile(r"-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?")
BOOLEANS = {"true": True, "false": False}


@dataclass(frozen=True)
class _Rule:
    type: str
    """The error's ``type``, as pydantic names a parse failure of that type."""
    msg: str

    def check(self, text: str) -> bool:
        if self.type == "bool_parsing":
            return text in BOOLEANS
        if self.type == "int_parsing":
            return INTEGER.fullmatch(text) is not None
        return NUMBER.fullmatch(text) is not None and math.isfinite(float(text))


RULES = {
    bool: _Rule("bool_parsing", "must be true or false"),
    int: _Rule("int_parsing", "must be an integer as JSON writes one (digits, '-' before a negative: 3, -1)"),
    float: _Rule("float_parsing", "must be a finite number as JSON writes one (45, -3.5, 1e-3)"),
}


def rule_for(annotation) -> _Rule | None:
    """The rule for a parameter declared ``annotation`` (``int``, ``float | None``, ...); None for text."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        kinds = {a for a in typing.get_args(annotation) if a is not type(None)}
    else:
        kinds = {annotation}
    if kinds == {bool}:
        return RULES[bool]
    if kinds == {int}:
        return RULES[int]
    if kinds and kinds <= {int, float}:
        return RULES[float]
    return None


@dataclass(frozen=True)
class _Checks:
    query: tuple[tuple[str, _Rule], ...]
    path: tuple[tuple[str, _Rule], ...]
    form: tuple[tuple[str, _Rule], ...]
    needs_key: bool


_CHECKS_ATTR = "_shadowgt_parameter_checks"
"""Where a route keeps its checks, worked out at its first request (routes are not hashable)."""


def _walk(dependant):
    """``dependant`` and every dependency below it."""
    yield dependant
    for sub in dependant.dependencies:
        yield from _walk(sub)


def _checks_of(route) -> _Checks:
    checks = getattr(route, _CHECKS_ATTR, None)
    if checks is None:
        every = list(_walk(route.dependant))

        def ruled(kind: str, only=lambda f: True):
            return tuple(dict.fromkeys((f.alias, r) for d in every for f in getattr(d, kind) if only(f)
                                       and (r := rule_for(f.field_info.annotation)) is not None))

        checks = _Checks(ruled("query_params"), ruled("path_params"),
                         ruled("body_params", lambda f: isinstance(f.field_info, params.Form)),
                         any(d.call is caller for d in every))
        setattr(route, _CHECKS_ATTR, checks)
    return checks


async def strict_parameters(request: Request) -> None:
    """Refuse a query, path or form value that is not the JSON text of its declared type (422)."""
    route = request.scope.get("route")
    if getattr(route, "dependant", None) is None:
        return
    checks = _checks_of(route)
    if not (checks.query or checks.path or checks.form):
        return
    if checks.needs_key:
        caller(request)  # a caller without a key learns nothing about the parameters: 401 first
    errors = []
    for name, rule in checks.path:
        text = request.path_params.get(name)
        if isinstance(text, str) and not rule.check(text):
            errors.append(_error("path", name, rule, text))
    for name, rule in checks.query:
        errors += [_error("query", name, rule, t) for t in request.query_params.getlist(name) if not rule.check(t)]
    if checks.form:
        form = await request.form()  # already parsed by FastAPI for this route: no second read
        errors += [_error("body", name, rule, t) for name, rule in checks.form
                   for t in form.getlist(name) if isinstance(t, str) and not rule.check(t)]
    if errors:
        raise RequestValidationError(errors)


def _error(where: str, name: str, rule: _Rule, text: str) -> dict:
    return {"type": rule.type, "loc": (where, name), "msg": f"{rule.msg}, not {text[:40]!r}", "input": text}
