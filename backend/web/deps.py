"""Annotated dependency aliases: the settings and the shared services of the app."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from ..settings import Settings


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


SettingsDep = Annotated[Settings, Depends(get_settings)]
