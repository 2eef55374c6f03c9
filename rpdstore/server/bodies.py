"""What the write API takes and answers: the JSON bodies, as pydantic models (and the spec's)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from rpdstore.devices import MAX_ID


class ParamBody(BaseModel):
    value: str = Field(description="The parameter's new value.")


class SettingsBody(BaseModel):
    config: str = Field(description="The whole .ini text of the settings table.")
    allow_named_alias: bool = Field(default=False, description="Allow a non-numeric alias.")


class KeyBody(BaseModel):
    key: str
    value: str
    section: str | None = Field(
        default=None, description='The [section]; "" the keys before any; none: where it is.'
    )


class ModuleSettingsBody(BaseModel):
    module: str
    alias: str = "0"
    config: str = ""


class DeviceBody(BaseModel):
    type: str = Field(description="sonar, laser, camera, ptu, ...")
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = Field(default=0.0, description="Degrees.")
    pitch: float = 0.0
    roll: float = 0.0
    base: int | None = Field(default=None, ge=0, le=MAX_ID, description="Mounted on; none: robot.")
    chaining: bool = False
    joint: str | None = Field(default=None, description="yaw, pitch, roll, x, y or z.")
    module: str | None = None
    alias: str | None = None
    id: int | None = Field(default=None, ge=0, le=MAX_ID, description="None: the next free id.")
    settings: ModuleSettingsBody | None = Field(
        default=None, description="The module alias implementing it, added in the same changeset."
    )


class NewRobotBody(BaseModel):
    name: str
    copy_of: str | None = Field(default=None, description="Copy this robot; none: an empty robot.")


class RenameBody(BaseModel):
    name: str = Field(description="The new name.")


class BulkBody(BaseModel):
    op: Literal["set_param", "unset_param", "set_settings", "remove_settings", "set_key"]
    name: str | None = Field(default=None, description="set_param, unset_param: the parameter.")
    value: str | None = Field(default=None, description="set_param, set_key: the value.")
    module: str | None = None
    alias: str | None = Field(default=None, description="set_key: a glob of aliases.")
    config: str | None = None
    key: str | None = None
    section: str | None = None
    robots: list[str] = Field(default=[], description="Robot names (globs allowed).")
    all: bool = Field(default=False, description="Every robot.")
    with_module: str | None = Field(default=None, description="Only robots with this module.")
    message: str | None = None


class RevertBody(BaseModel):
    force: bool = False
    message: str | None = None


class Written(BaseModel):
    changeset: int | None = Field(description="The new changeset; none: nothing changed.")
    robots: list[str]
    etag: str
