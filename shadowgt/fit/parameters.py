"""A fit's free parameters: paths into a job request, their bounds, and the request at given values.

A parameter is named by its path in the request's JSON, in that field's unit:
``camera.rotation_deg.yaw``, ``camera.position_m[0]``, ``camera.hfov_deg``,
``camera.intrinsics.fx_px``, ``scene.objects[3].height_m``,
``scene.objects[0].position_m[1]``, ``scene.objects[2].yaw_deg`` … any number
of the request. Three are not plain fields:

* ``time.clock_offset_s``: seconds added to the camera's clock before the sun is
  computed (true time = camera clock + offset);
* ``scene.objects[k].height_scale`` for a ``buildings`` object: one factor on
  every feature's height (nominal 1);
* a camera given by ``look_at_m`` (or ``rotation_matrix``) whose
  ``camera.rotation_deg.*`` is free is first converted to the same orientation as
  ``rotation_deg`` (yaw, pitch, roll), which the fitted request then carries.

Bounds ``[low, high]`` are values of the field (not offsets from it) and must
hold the request's own (nominal) value.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from pydantic import ValidationError

from shadowgt import settings as limits
from shadowgt.errors import FitError
from shadowgt.request import JobRequest, RequestFieldError

CLOCK = "time.clock_offset_s"
"""The camera clock's offset (s): true time = camera clock + offset."""
HEIGHT_SCALE = "height_scale"
"""The last key of a ``buildings`` object's height factor."""

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_INDEX = re.compile(r"\[([0-9]{1,6})\]")


def parse_path(path: str) -> tuple[str | int, ...]:
    """``"scene.objects[3].height_m"`` → ``("scene", "objects", 3, "height_m")``; FitError naming ``free``."""
    if not isinstance(path, str) or not path or len(path) > 200:
        raise FitError(("free",), "a free parameter is a field's path such as camera.rotation_deg.yaw")
    keys: list[str | int] = []
    pos = 0
    while pos < len(path):
        if keys and path[pos] == ".":
            pos += 1
        m = _NAME.match(path, pos) if (not keys or path[pos - 1] == ".") else None
        if m:
            keys.append(m.group(0))
            pos = m.end()
            while (mi := _INDEX.match(path, pos)):
                keys.append(int(mi.group(1)))
                pos = mi.end()
            continue
        raise FitError(("free", path), "is not a field path: names joined by dots, list items as [n] "
                                       "(camera.position_m[0], scene.objects[3].height_m)")
    return tuple(keys)


@dataclass(frozen=True)
class FreeParameter:
    """One free parameter: its path, bounds and nominal value (the field's unit)."""

    name: str
    keys: tuple
    low: float
    high: float
    nominal: float

    @property
    def span(self) -> float:
        return self.high - self.low

    def normalise(self, value: float) -> float:
        return (value - self.low) / self.span

    def value(self, x: float) -> float:
        """The value at normalised ``x`` in [0, 1] (clipped)."""
        return self.low + min(1.0, max(0.0, float(x))) * self.span


def _get(d: Any, keys: tuple):
    for k in keys:
        if isinstance(k, int):
            if not isinstance(d, list) or not 0 <= k < len(d):
                return None
            d = d[k]
        else:
            if not isinstance(d, dict) or k not in d:
                return None
            d = d[k]
    return d


def _set(d: Any, keys: tuple, value: float) -> None:
    for k in keys[:-1]:
        d = d[k]
    d[keys[-1]] = value


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _rotation_deg_of(request: JobRequest) -> dict:
    """The camera's orientation as yaw, pitch and roll (degrees), whichever way the request gives it."""
    import numpy as np

    from shadowgt.camera import camera_frame
    from shadowgt.pose import rotation_deg_from_matrix

    f = camera_frame(request.camera)
    r = np.array([f.right, -f.up, f.forward])
    return {k: round(float(v), 12) for k, v in rotation_deg_from_matrix(r).items()}


def buildings_with_height_scale(obj: dict, scale: float) -> dict:
    """A ``buildings`` object (JSON) with every feature's height times ``scale``."""
    from shadowgt.request.buildings import _height_of

    out = copy.deepcopy(obj)
    prop = out.get("height_property", "height")
    default = out.get("default_height_m")
    gj = out["geojson"]
    feats = [gj] if gj.get("type") == "Feature" else gj.get("features", [])
    for feat in feats:
        props = feat.get("properties")
        h = _height_of(props, prop)
        h = default if h is None else h
        if h is not None:
            if not isinstance(props, dict):
                feat["properties"] = props = {}
            props[prop] = min(h * scale, limits.MAX_BUILDING_HEIGHT_M)
    if default is not None:
        out["default_height_m"] = min(default * scale, limits.MAX_BUILDING_HEIGHT_M)
    return out


class ParameterSpace:
    """The free parameters of a request, and the request at any of their values.

    Parameters
    ----------
    request : JobRequest
        The nominal request.
    free : mapping of str to (float, float)
        Path → ``[low, high]`` in the field's unit (see the module).
    context : dict, optional
        The validation context candidates are validated with (``mesh_loader``, ``assets``).

    Raises
    ------
    FitError
        Naming ``free.<path>``: not a number of the request, bounds not ``low < high``, bounds
        that exclude the nominal value, a bound at which the request is not valid.
    """

    def __init__(self, request: JobRequest, free: Mapping[str, Sequence[float]], *, context: dict | None = None):
        if not free:
            raise FitError(("free",), "name at least one free parameter, e.g. {\"camera.rotation_deg.yaw\": [-5, 5]}")
        if len(free) > limits.MAX_FIT_PARAMETERS:
            raise FitError(("free",), f"at most {limits.MAX_FIT_PARAMETERS} free parameters a fit")
        self.nominal_request = request
        self.context = dict(context or {})
        self.base, self.converted_from = base_json(request, list(free))
        self.params = [self._parameter(name, bounds) for name, bounds in free.items()]
        for p in self.params:
            for bound in (p.low, p.high):
                values = [bound if q is p else q.nominal for q in self.params]
                try:
                    self.request_at(values)
                except FitError as e:
                    raise FitError(("free", p.name), f"at {bound:g} the request is not valid: {e.msg}") from None

    def __len__(self) -> int:
        return len(self.params)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.params]

    @property
    def nominal(self) -> list[float]:
        return [p.nominal for p in self.params]

    def _parameter(self, name: str, bounds: Sequence[float]) -> FreeParameter:
        loc = ("free", name)
        keys = parse_path(name)
        if (not isinstance(bounds, (list, tuple)) or len(bounds) != 2 or not all(_is_number(b) for b in bounds)
                or not all(math.isfinite(float(b)) for b in bounds)):
            raise FitError(loc, "bounds are [low, high]: two finite numbers in the field's unit")
        low, high = float(bounds[0]), float(bounds[1])
        if not low < high:
            raise FitError(loc, f"bounds [{low:g}, {high:g}] must have low < high")
        nominal = nominal_value(self.base, name, keys)
        if not low <= nominal <= high:
            how = f" (from {self.converted_from})" if self.converted_from and name.startswith("camera.rotation_deg.") else ""
            raise FitError(loc, f"bounds [{low:g}, {high:g}] exclude the request's value {nominal:.6g}{how}: "
                                "bounds are values of the field, around the request's own")
        return FreeParameter(name=name, keys=keys, low=low, high=high, nominal=nominal)

    def request_json(self, values: Sequence[float]) -> dict:
        """The request's JSON with every free parameter at ``values`` (the clock left out: see
        :meth:`clock_offset_s`)."""
        d = copy.deepcopy(self.base)
        for p, v in zip(self.params, values):
            if p.name == CLOCK:
                continue
            if p.keys[-1] == HEIGHT_SCALE and p.keys[:2] == ("scene", "objects"):
                d["scene"]["objects"][p.keys[2]] = buildings_with_height_scale(d["scene"]["objects"][p.keys[2]], v)
            else:
                _set(d, p.keys, float(v))
        return d

    def request_at(self, values: Sequence[float]) -> JobRequest:
        """The validated request with every free parameter at ``values``; FitError when it is not valid."""
        return self.validate(self.request_json(values))

    def validate(self, d: dict) -> JobRequest:
        try:
            req = JobRequest.model_validate(d, context=self.context or None)
        except ValidationError as e:
            from shadowgt.request import format_validation_errors

            raise FitError(("request",), "; ".join(format_validation_errors(e))[:500]) from None
        except RequestFieldError as e:
            raise FitError(("request", *e.loc), e.msg) from None
        keep_geometry(self.nominal_request, req)
        return req

    def clock_offset_s(self, values: Sequence[float]) -> float:
        """The clock offset (s) at ``values``: the free one, else the request's own."""
        for p, v in zip(self.params, values):
            if p.name == CLOCK:
                return float(v)
        return nominal_clock_offset_s(self.nominal_request)

    def fitted_request(self, values: Sequence[float]) -> JobRequest:
        """The request at ``values`` as a job would take it, the fitted clock offset in ``time.clock_offset_s``."""
        d = self.request_json(values)
        if CLOCK in self.names:
            d["time"]["clock_offset_s"] = self.clock_offset_s(values)
        return self.validate(d)


def nominal_value(base: dict, name: str, keys: tuple | None = None) -> float:
    """The request's value of a free parameter (its JSON as :func:`base_json` makes it); FitError naming it."""
    keys = parse_path(name) if keys is None else keys
    loc = ("free", name)
    if name == CLOCK:
        v = _get(base, keys)
        return float(v) if _is_number(v) else 0.0
    if keys[-1] == HEIGHT_SCALE and len(keys) == 4 and keys[:2] == ("scene", "objects"):
        obj = _get(base, keys[:3])
        if not isinstance(obj, dict) or obj.get("type") != "buildings":
            raise FitError(loc, "height_scale is a buildings object's factor on its heights; this object is "
                                + (f"a {obj.get('type')}" if isinstance(obj, dict) else "not in the scene"))
        return 1.0
    v = _get(base, keys)
    if v is None:
        raise FitError(loc, "the request has no such field (or it is not set): name a number the request "
                            "holds, e.g. camera.rotation_deg.yaw or scene.objects[0].height_m")
    if not _is_number(v):
        raise FitError(loc, f"is not a number of the request (it holds {type(v).__name__}); name one number, "
                            "a vector's element as [n]")
    return float(v)


def base_json(request: JobRequest, names: Sequence[str]) -> tuple[dict, str | None]:
    """The request's JSON the free parameters ``names`` are set in, and what its camera was converted from:
    a camera whose ``camera.rotation_deg.*`` is free and that looks by ``look_at_m`` or ``rotation_matrix``
    turns through yaw, pitch and roll from where it looks (None: not converted)."""
    base = request.model_dump(mode="json")
    if any(p.startswith("camera.rotation_deg.") for p in names) and request.camera.rotation_deg is None:
        how = "look_at_m" if request.camera.look_at_m is not None else "rotation_matrix"
        base["camera"].update(rotation_deg=_rotation_deg_of(request), look_at_m=None, up_m=None, rotation_matrix=None)
        return base, how
    return base, None


def nominal_clock_offset_s(request: JobRequest) -> float:
    """The request's own ``time.clock_offset_s`` (seconds; every form of ``time`` has one, default 0)."""
    return float(request.time.clock_offset_s)


def keep_geometry(source: JobRequest, target: JobRequest) -> None:
    """Meshes whose geometry ``source`` holds (loaded from files) keep it in ``target``."""
    from shadowgt.request import Mesh

    for a, b in zip(source.scene.objects, target.scene.objects):
        if isinstance(a, Mesh) and isinstance(b, Mesh) and a.attached_geometry is not None and b.attached_geometry is None:
            b.attach_geometry(*a.attached_geometry)
