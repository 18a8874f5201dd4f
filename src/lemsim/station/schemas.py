"""Pydantic schemas of every message a client may send (HTTP bodies and WebSocket messages).

Nothing a client sends is evaluated: names are looked up in fixed tables (scenarios, channels,
malfunctions, snapshots), numbers are range-checked, unknown fields are refused.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field

#: the largest WebSocket text message the server parses (longer ones get an error reply)
MAX_WS_MESSAGE_BYTES = 4096
#: the largest HTTP request body
MAX_HTTP_BODY_BYTES = 16384
Name = Annotated[str, Field(min_length=1, max_length=80, pattern=r"^[A-Za-z0-9_.\-\[\] ]+$")]
ChannelName = Annotated[str, Field(min_length=1, max_length=80, pattern=r"^[A-Za-z0-9_.]+$")]
Rate = Literal["1", "2", "10", "max"]


class _Msg(BaseModel):
    # strict: a boolean is true or false (not "yes" or 1), a number is not a boolean
    model_config = ConfigDict(extra="forbid", strict=True)


class RunRequest(_Msg):
    rate: Rate | None = Field(None, description="time acceleration: ×1, ×2, ×10 or as fast as possible")


class RateRequest(_Msg):
    rate: Rate


class ResetRequest(_Msg):
    scenario: Name | None = Field(None, description="a built-in scenario (default: the present one)")


class SnapshotRequest(_Msg):
    name: Name | None = None


class RestoreRequest(_Msg):
    name: Name


class Condition(_Msg):
    """Arm on ``channel op value`` (checked on every frame's telemetry: it acts from the next frame)."""

    channel: ChannelName
    op: Literal["<", "<=", ">", ">="]
    value: float = Field(allow_inf_nan=False)


class MalfunctionRequest(_Msg):
    action: Literal["insert", "remove"]
    name: Name
    when: Condition | None = None


class Subscribe(_Msg):
    type: Literal["subscribe"]
    channels: list[ChannelName] = Field(max_length=256)
    rate_hz: float = Field(10.0, ge=0.2, le=30.0)


class Ping(_Msg):
    type: Literal["ping"]


class Crew(_Msg):
    """The crew's controls. Absent fields keep their last value."""

    type: Literal["crew"]
    throttle_manual: bool | None = Field(None, description="throttle in manual (overrides the LGC/sequencer)")
    throttle: float | None = Field(None, ge=0.0, le=1.0, description="throttle lever, fraction of rated thrust")
    aca: list[Annotated[float, Field(ge=-1.0, le=1.0)]] | None = Field(
        None, min_length=3, max_length=3, description="attitude controller deflection about body X, Y, Z")
    rod_click: Literal[-1, 1] | None = Field(None, description="rate-of-descent switch: +1 up, −1 down")
    redesignate: Literal["long", "short"] | None = Field(
        None, description="landing-point-designator click: the site one step downrange (long) or uprange")
    attitude_hold: bool | None = Field(None, description="PGNS attitude hold (true) or automatic (false)")
    ttca: list[Literal[-1, 0, 1]] | None = Field(
        None, min_length=3, max_length=3, description="translation controller along body X, Y, Z")
    abort: bool | None = Field(None, description="ABORT (the LGC's ascent guidance on the DPS)")
    abort_stage: bool | None = Field(None, description="ABORT STAGE (the LGC stages, ascent guidance on the APS)")
    engine_stop: bool | None = Field(None, description="ENGINE STOP: the DPS off")
    stage: bool | None = Field(None, description="STAGE: the descent stage left behind (irreversible)")


WsMessage = Annotated[Union[Subscribe, Ping, Crew], Field(discriminator="type")]
