"""FastAPI dependencies, as ``Annotated`` aliases."""

from __future__ import annotations

from typing import Annotated

import redis
from fastapi import Depends, Request
from fastapi.exceptions import RequestValidationError

from shadowgt.queue import JobQueue
from shadowgt.settings import Settings
from shadowgt.store import DataDir


def get_settings_dep(request: Request) -> Settings:
    return request.app.state.settings


def get_queue(request: Request) -> JobQueue:
    return request.app.state.queue


def get_data_dir(request: Request) -> DataDir:
    return request.app.state.data_dir


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
QueueDep = Annotated[JobQueue, Depends(get_queue)]
DataDirDep = Annotated[DataDir, Depends(get_data_dir)]


def make_redis(url: str) -> redis.Redis:
    # Short timeouts: an unreachable Redis must become a 503 quickly, not a hung request.
    return redis.Redis.from_url(url, socket_connect_timeout=2, socket_timeout=10, health_check_interval=30)


def single_query_values(request: Request) -> None:
    """Refuse a query parameter the route declares given more than once (``?limit=1&limit=2``).

    Every declared query parameter takes one value; FastAPI would quietly keep the last, and the
    caller would not learn that the others were dropped.
    """
    route = request.scope.get("route")
    declared = {p.alias for p in getattr(getattr(route, "dependant", None), "query_params", [])}
    twice = sorted({k for k, _ in request.query_params.multi_items()
                    if k in declared and len(request.query_params.getlist(k)) > 1})
    if twice:
        raise RequestValidationError([{"type": "value_error", "loc": ("query", k),
                                       "msg": "given more than once: this parameter takes a single value",
                                       "input": request.query_params.getlist(k)} for k in twice])
