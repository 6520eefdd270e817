"""What every part of the request shares: the strict base model, number and vector types, field errors.

Every model forbids unknown fields, so a typo such as ``heigth_m`` is an error
that names the field instead of being silently ignored, and refuses ``true`` or
``false`` where a number goes. Units ride in field names (``_m`` metres,
``_deg`` degrees, ``_s`` seconds, ``_px`` pixels).
"""

from __future__ import annotations

import inspect
import math
import re
from typing import Annotated, ClassVar

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, Strict, model_validator

from shadowgt import settings as limits

Number = Annotated[float, Strict()]
"""A JSON number (an integer is fine): never a string such as ``"2_0"`` or ``" 2 "``, never true or false."""
Flag = Annotated[bool, Strict()]
"""true or false: never 0, 1, "yes" or "off" (lax pydantic reads them as booleans)."""
Count = Annotated[int, Strict()]
"""A JSON integer: never a string, a float or true (pydantic's lax mode reads ``true`` as 1)."""


class RequestFieldError(ValueError):
    """A cross-field check that names the field it is about.

    Parameters
    ----------
    loc : tuple
        The field's path below the model that raised it, e.g. ``("time", "end")``
        or ``("scene", "objects", 2, "asset")``; :func:`format_validation_errors`
        and the API put the model's own path in front.
    msg : str
        What is wrong and what to do, in the contract's terms.
    """

    def __init__(self, loc: tuple[str, ...], msg: str):
        super().__init__(f"{'.'.join(map(str, loc))}: {msg}")
        self.loc = loc
        self.msg = msg


def _field_error(loc: tuple[str, ...], msg: str) -> ValueError:
    # pydantic reports a ValueError raised in a model validator at the model's
    # own location; prefixing the field path keeps the error naming the field.
    return RequestFieldError(loc, msg)


def _finite_vector(n: int):
    def check(v: list[float]) -> list[float]:
        if len(v) != n:
            raise ValueError(f"must have exactly {n} numbers, got {len(v)}")
        for x in v:
            if not math.isfinite(x):
                raise ValueError("must be finite numbers")
            if abs(x) > limits.MAX_SCENE_EXTENT_M:
                raise ValueError(f"coordinates must lie within {limits.MAX_SCENE_EXTENT_M:g} m of the origin")
        return v

    return check


def _holds_bool(v) -> bool:
    # One level deep (a vector): deeper lists (footprints, rotation matrices) are left to the
    # strict Number type, which refuses booleans too, so 512,000 vertices cost no Python calls.
    return isinstance(v, bool) or (isinstance(v, list) and any(isinstance(x, bool) for x in v))


# A numpydoc section heading ("Attributes" over a dashed line) ends the part of a model's
# docstring that its JSON schema carries as the description.
_NUMPYDOC_SECTION = re.compile(r"\n\s*\n(?=[A-Z][A-Za-z ]*\n-{3,}\s*(\n|$))")


def schema_description(model: type) -> str | None:
    """The description a model's JSON schema carries: its docstring up to the first numpydoc section.

    The sections (``Attributes``, ``Notes``, ...) are the user's reference in the
    docs; the schema (OpenAPI, the lab form's hints) keeps the opening lines.
    None when the model says ``_schema_summary = False``.
    """
    if not model.__dict__.get("_schema_summary", True) or not model.__doc__:
        return None
    return _NUMPYDOC_SECTION.split(inspect.cleandoc(model.__doc__), maxsplit=1)[0] or None


class _Strict(BaseModel):
    """The base of every request model: unknown fields and booleans for numbers are errors."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    _schema_summary: ClassVar[bool] = True
    """Whether the JSON schema describes the model with its docstring's opening (False: no description)."""

    @classmethod
    def __get_pydantic_json_schema__(cls, core_schema, handler):
        json_schema = handler(core_schema)
        target = handler.resolve_ref_schema(json_schema)
        description = schema_description(cls)
        if description is None:
            target.pop("description", None)
        else:
            target["description"] = description
        return json_schema

    @model_validator(mode="before")
    @classmethod
    def _no_booleans_for_numbers(cls, data):
        # Lax pydantic reads true as 1.0: a typo'd boolean must not become a coordinate.
        if isinstance(data, dict):
            for name, field in cls.model_fields.items():
                if field.annotation is not bool and _holds_bool(data.get(name)):
                    raise RequestFieldError((name,), "must be a number, not true or false")
        return data


Vec3 = Annotated[
    list[Number],
    Field(min_length=3, max_length=3, description="ENU metres [east, north, up]"),
    AfterValidator(lambda v: _check_vec(v)),
]
"""ENU metres ``[east, north, up]``: three finite numbers within ``MAX_SCENE_EXTENT_M`` of the origin."""
Vec2 = Annotated[
    list[Annotated[Number, Field(ge=-limits.MAX_SCENE_EXTENT_M, le=limits.MAX_SCENE_EXTENT_M)]],
    Field(min_length=2, max_length=2, description="ENU metres [east, north]"),
]
"""ENU metres ``[east, north]``. Checked by pydantic-core alone (no Python call per vertex): a scene may hold
512,000 of them."""
Color = Annotated[
    list[Annotated[Number, Field(ge=0.0, le=1.0)]],
    Field(min_length=3, max_length=3, description="linear RGB, each channel in [0, 1]"),
]
"""Linear (not sRGB-encoded) ``[red, green, blue]``, each channel in [0, 1]."""
PositiveLength = Annotated[Number, Field(gt=limits.MIN_OBJECT_SIZE_M, le=limits.MAX_SCENE_EXTENT_M)]
"""A size in metres: more than ``MIN_OBJECT_SIZE_M``, at most ``MAX_SCENE_EXTENT_M``."""


def _check_vec(v: list[float]) -> list[float]:
    return _finite_vector(len(v))(v)


def format_validation_errors(exc) -> list[str]:
    """``pydantic.ValidationError`` → lines ``field.path: reason``.

    A :class:`RequestFieldError` raised inside a model adds its own ``loc`` to
    the model's path, so the line names the field, e.g.
    ``time.end: must not be before time.start``.
    """
    from shadowgt.request.error_text import plain_errors  # pydantic's branch names and phrasing gone

    return [f"{'.'.join(map(str, e['loc'])) or '(body)'}: {e['msg']}" for e in plain_errors(exc.errors())]
