"""FastAPI dependencies, as ``Annotated`` aliases."""

from __future__ import annotations

from typing import Annotated

import redis
from fastapi import Depends, Request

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
