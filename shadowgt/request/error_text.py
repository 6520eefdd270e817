"""Validation errors in the contract's terms: field paths and plain words, never pydantic's internals.

pydantic reports an error at a location that names, besides the fields, the branches it tried:
a union's members (``TimeRange``, ``function-after[_plannable_year(), …]``), and words of its
own (``List should have at least 2 items after validation``, ``Value error, …``, ``Input should
be a valid dictionary or instance of TimeRange``). :func:`plain_errors` turns pydantic's error
list into one a person reads:

- of a union's branches, only those the input was meant for are kept: a branch that failed
  because the input is not of its kind at all (an object given where a date was tried) is
  dropped when another branch got further; when none did, one error says what the field may be
  (``must be an ISO 8601 date and time or an object``);
- a branch's name leaves the location (a discriminated union's tag, the object's own ``type``
  value such as ``"cylinder"``, stays: it is a value of the contract);
- a cross-field check (:class:`~shadowgt.request.base.RequestFieldError`) names its field;
- messages lose pydantic's phrasing.

The service's 422 handler and the CLI's error lines both use it.
"""

from __future__ import annotations

import re

__all__ = ["plain_errors", "is_branch", "plain_message"]

_BRANCH = re.compile(r"[\[\]()]|^(function|json|lax|tagged|nullable|constrained|chain|default|union|model|typed"
                     r"|definition|is|list|dict|tuple|set|frozenset)-")
"""A location part that is a core schema's name (``function-after[…]``, ``json-or-python[…]``, ``list[…]``)."""

_NOT_ITS_KIND = {
    "model_type", "model_attributes_type", "dict_type", "list_type", "tuple_type", "set_type", "string_type",
    "float_type", "int_type", "bool_type", "datetime_type", "date_type", "time_type", "is_instance_of",
    "none_required", "union_tag_invalid", "union_tag_not_found",
}
"""Error types that mean "the input is not this branch's kind of value" (a string that does not parse as
a date was meant for the date: ``datetime_parsing`` is not one of them)."""

_KIND_WORDS = {
    "model_type": "a JSON object", "model_attributes_type": "a JSON object", "dict_type": "a JSON object",
    "list_type": "a list", "tuple_type": "a list", "set_type": "a list", "string_type": "a string",
    "float_type": "a number", "float_parsing": "a number", "int_type": "a whole number", "int_parsing": "a whole number",
    "bool_type": "true or false", "bool_parsing": "true or false", "datetime_type": "an ISO 8601 date and time",
    "datetime_parsing": "an ISO 8601 date and time", "datetime_from_date_parsing": "an ISO 8601 date and time",
    "date_type": "an ISO 8601 date", "date_parsing": "an ISO 8601 date", "none_required": "null",
}


def _model_names() -> set[str]:
    from pydantic import BaseModel

    names, todo = set(), [BaseModel]
    while todo:
        for sub in todo.pop().__subclasses__():
            if sub.__name__ not in names:
                names.add(sub.__name__)
                todo.append(sub)
    return names


def is_branch(part, models: set[str] | None = None) -> bool:
    """Whether a location part names a validator's branch rather than a field: a core schema's
    name, or a model class's (a union member). Ints (list indices) and field names are not."""
    if not isinstance(part, str):
        return False
    return bool(_BRANCH.search(part)) or part in (models if models is not None else _model_names())


_REWRITES: list[tuple[re.Pattern, str]] = [
    (re.compile(r"^Value error, "), ""),
    (re.compile(r"^Assertion failed, "), ""),
    (re.compile(r"^(List|Tuple|Set|Dictionary|String|Value) should have at (least|most) (\d+) (items?|characters?) "
                r"after validation, not (\d+)$"), r"should have at \2 \3 \4, not \5"),
    (re.compile(r"^Input should be a valid dictionary or instance of \w+$"), "must be a JSON object"),
    (re.compile(r"^Input should be a valid dictionary or object to extract fields from$"), "must be a JSON object"),
    (re.compile(r"^Input should be a valid dictionary$"), "must be a JSON object"),
    (re.compile(r"^Input should be a valid datetime or date, (.+)$"),
     r"must be an ISO 8601 date and time such as 2012-06-23T15:00:00 (\1)"),
    (re.compile(r"^Input should be a valid datetime, (.+)$"),
     r"must be an ISO 8601 date and time such as 2012-06-23T15:00:00 (\1)"),
    (re.compile(r"^Input should be a valid datetime$"), "must be an ISO 8601 date and time such as 2012-06-23T15:00:00"),
    (re.compile(r"^Input should be an instance of \w+$"), "is not a value of the right kind"),
    (re.compile(r"^Input tag '(.*)' found using '(\w+)' does not match any of the expected tags: (.+)$"),
     r"\2 '\1' is not one of \3"),
    (re.compile(r"^Unable to extract tag using discriminator '(\w+)'$"), r"needs a '\1': one of the object types"),
]


def plain_message(msg: str) -> str:
    """pydantic's message in plain words (the rest of its messages already read plainly)."""
    for rx, repl in _REWRITES:
        msg = rx.sub(repl, msg)
    return msg


def _split(loc: tuple, models: set[str]) -> tuple[tuple, str | None, tuple]:
    """(the fields before the first branch, that branch, the rest)."""
    for i, part in enumerate(loc):
        if is_branch(part, models):
            return tuple(loc[:i]), part, tuple(loc[i + 1:])
    return tuple(loc), None, ()


def _pick_branches(errors: list[dict], models: set[str]) -> list[dict]:
    """Of each union's branches, the errors of those the input was meant for (see the module's doc)."""
    out: list[dict] = []
    unions: dict[tuple, dict[str, list[dict]]] = {}
    order: list = []
    for err in errors:
        loc = tuple(err.get("loc", ()))
        # The key of an extra field is the caller's own, whatever it looks like: never a branch.
        own = loc[-1:] if err.get("type") == "extra_forbidden" else ()
        head, branch, rest = _split(loc[:len(loc) - len(own)], models)
        if branch is None:
            head = loc
        else:
            rest = rest + own
        if branch is None:
            order.append(err)
            continue
        if head not in unions:
            unions[head] = {}
            order.append(head)
        unions[head].setdefault(branch, []).append({**err, "loc": head + rest, "_rest": rest})
    for item in order:
        if isinstance(item, dict):
            out.append(item)
            continue
        branches = unions[item]
        meant = [errs for errs in branches.values()
                 if not all(not e["_rest"] and e.get("type") in _NOT_ITS_KIND for e in errs)]
        if meant:
            # Recurse: a branch may hold a union of its own.
            out.extend(_pick_branches([{k: v for k, v in e.items() if k != "_rest"} for errs in meant for e in errs], models))
        else:
            kinds = []
            for errs in branches.values():
                for e in errs:
                    word = _KIND_WORDS.get(e.get("type"), None)
                    if word and word not in kinds:
                        kinds.append(word)
            first = next(iter(branches.values()))[0]
            msg = f"must be {' or '.join(kinds)}" if kinds else plain_message(first.get("msg", ""))
            out.append({**{k: v for k, v in first.items() if k != "_rest"}, "loc": item, "type": "union_type", "msg": msg})
    return out


def plain_errors(errors: list[dict]) -> list[dict]:
    """pydantic's ``ValidationError.errors()`` → the same dicts in the contract's terms.

    Parameters
    ----------
    errors : list of dict
        As ``ValidationError.errors()`` (or FastAPI's ``RequestValidationError.errors()``)
        gives them: ``type``, ``loc``, ``msg``, ``input``, ``ctx``.

    Returns
    -------
    list of dict
        ``loc`` (a tuple of field names and list indices: no branch names) and ``msg`` (plain
        words); a cross-field check's own location is appended to ``loc``; ``ctx`` is dropped.
    """
    flat = []
    for err in errors:
        err = dict(err)
        loc = tuple(err.get("loc", ()))
        inner = (err.get("ctx") or {}).get("error")
        # A RequestFieldError (shadowgt.request.base, which imports this module: no import back).
        if isinstance(inner, ValueError) and isinstance(getattr(inner, "loc", None), (tuple, list)) and hasattr(inner, "msg"):
            loc = loc + tuple(inner.loc)
            err["msg"] = inner.msg
        err["loc"] = loc
        err.pop("ctx", None)
        flat.append(err)
    models = _model_names()
    out = []
    seen = set()
    for err in _pick_branches(flat, models):
        last = len(err["loc"]) - 1 if err.get("type") == "extra_forbidden" else None
        err["loc"] = tuple(p for i, p in enumerate(err["loc"]) if i == last or not is_branch(p, models))
        err["msg"] = plain_message(str(err.get("msg", "")))
        key = (err["loc"], err["msg"])
        if key not in seen:  # two branches saying the same of the same field say it once
            seen.add(key)
            out.append(err)
    return out
