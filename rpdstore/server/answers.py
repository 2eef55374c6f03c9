"""The read routes' answers as the OpenAPI spec declares them (pydantic models).

The routes build their JSON themselves (a settings read is tens of microseconds,
and a model per answer would cost more than the query): these models are the
spec's word on that JSON, which the schemathesis test holds the routes to.
"""

from __future__ import annotations

from pydantic import BaseModel, Field


class RobotName(BaseModel):
    robot: str


class Robots(BaseModel):
    robots: list[str] = Field(description="In RPD_list order.")


class Param(BaseModel):
    robot: str
    name: str
    value: str


class Settings(BaseModel):
    robot: str
    module: str
    alias: str = Field(description='The alias asked for; a blank one is "0".')
    config: str = Field(description="The settings block: .ini text.")


class Aliases(BaseModel):
    robot: str
    module: str
    num_alias: int
    aliases: list[str] = Field(description="In numeric order.")


class Polygon(BaseModel):
    x: list[float]
    y: list[float]


class Shape(Polygon):
    robot: str


class Pose(BaseModel):
    x: float
    y: float
    z: float
    yaw: float = Field(description="Degrees, as are pitch and roll.")
    pitch: float
    roll: float


class Device(BaseModel):
    id: int
    type: str
    base: int | None = Field(description="The device it is mounted on; none: the robot.")
    chaining: bool
    pose: Pose = Field(description="Relative to its base.")
    joint: str | None
    module: str | None
    alias: str | None
    params: dict[str, str]
    inferred: bool = Field(description="Inferred from a HAD_* module (no device table).")


class Devices(BaseModel):
    robot: str
    devices: list[Device]


class DevicePose(BaseModel):
    robot: str
    device: int
    pose: Pose = Field(description="In the robot frame.")
    static: bool = Field(description="No joint on the chain: the pose never changes.")
    chain: list[int] = Field(description="Device ids from the robot frame out to the device.")
    joints: dict[str, float] = Field(description="The joint values used, by device id.")


class NamedValue(BaseModel):
    name: str
    value: str


class ModuleSettings(BaseModel):
    module: str
    alias: str
    config: str


class RobotResource(BaseModel):
    robot: str
    revision: int = Field(description='The newest changeset that touched it: ETag "cN".')
    params: list[NamedValue]
    settings: list[ModuleSettings]
    devices: list[Device]
    shape: Polygon | None


class Changeset(BaseModel):
    id: int
    time: str
    actor: str
    message: str
    command: str
    source: str | None
    reverts: int | None
    robots: int = Field(description="How many robots it touched.")
    tables: int = Field(description="How many tables bound to no robot it touched.")
    selection: bool


class History(BaseModel):
    changesets: list[Changeset] = Field(description="Newest first.")


class ChangesetDiff(Changeset):
    diff: list[str] = Field(description="What it changed, a line each.")
