"""What an agent's cores must know of the simulator they play on: the robot, its camera's noise and the field.

A *platform* bundles three pieces of data that already have one home each —
the robot model (:mod:`shared.robots`: camera chain, joints, posture), the
vision noise (:mod:`shared.vision_model`) and the default field
(:mod:`shared.field`) — plus the team-channel codec that fits the server's
message size. The localizer, tracker and coordinator take a platform name as
a setting and never look at the server itself: only agent_io speaks a
server's protocol.

==============  =======  ===============  ==================  =============
platform        robot    vision           field               channel codec
==============  =======  ===============  ==================  =============
``simspark``    Nao      SimSpark noise   ``simspark``        20-char text
``rcssservermj`` T1      noise-free       ``rcssservermj_7v7`` 10 bytes
==============  =======  ===============  ==================  =============

:func:`platform_of_server` maps a server URL scheme (``simspark://``,
``mujoco://``) to its platform.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING
from urllib.parse import urlparse

from shared.robots import NAO, T1, RobotModel
if TYPE_CHECKING:
    from shared.field import FieldModel
from shared.vision_model import MUJOCO_MEASUREMENT_MODEL, MUJOCO_VISION, SIMSPARK_VISION, VisionModel

__all__ = ["Platform", "PLATFORMS", "platform_by_name", "platform_of_server", "SERVER_SCHEMES", "parse_server_url"]


@dataclass(frozen=True)
class Platform:
    """One simulator's robot, vision noise, default field name and channel codec ("text" or "compact")."""

    name: str
    robot: RobotModel
    vision: VisionModel
    field: str
    #: "text": SimSpark's 20 printable characters; "compact": rcssservermj's 10 bytes
    codec: str
    #: the measurement model the localizer and tracker use (``vision`` plus our model's own
    #: errors); None: ``vision`` itself
    measurement: VisionModel | None = None
    #: the vision perceptor reports field lines (SimSpark does; rcssservermj only markers)
    sees_lines: bool = True
    #: the robot's measured motion profile (shared.motion_profile) the coordinator plans with;
    #: empty: none measured on this server
    motion_profile: str = ""

    def field_model(self, name: str = "") -> "FieldModel":
        """The field model called ``name`` (:func:`shared.field.field_by_name`); empty: this platform's."""
        from shared.field import field_by_name

        return field_by_name(name or self.field)

    @property
    def measurement_model(self) -> VisionModel:
        """The vision noise the cores' likelihoods assume."""
        return self.measurement or self.vision


SIMSPARK = Platform("simspark", NAO, SIMSPARK_VISION, "simspark", "text")
RCSSSERVERMJ = Platform(
    "rcssservermj", T1, MUJOCO_VISION, "rcssservermj_7v7", "compact", MUJOCO_MEASUREMENT_MODEL, sees_lines=False,
    motion_profile="T1",
)

PLATFORMS: dict[str, Platform] = {p.name: p for p in (SIMSPARK, RCSSSERVERMJ)}

#: server URL scheme -> platform name
SERVER_SCHEMES: dict[str, str] = {"simspark": "simspark", "mujoco": "rcssservermj"}


def platform_by_name(name: str) -> Platform:
    """The platform called ``name``; ValueError naming the known ones otherwise."""
    try:
        return PLATFORMS[name]
    except KeyError:
        raise ValueError(f"unknown platform {name!r}; known: {', '.join(sorted(PLATFORMS))}") from None


def platform_of_server(scheme: str) -> Platform:
    """The platform of a server URL scheme (``simspark`` or ``mujoco``)."""
    try:
        return PLATFORMS[SERVER_SCHEMES[scheme]]
    except KeyError:
        raise ValueError(f"unknown server scheme {scheme!r}; known: {', '.join(SERVER_SCHEMES)}") from None


def parse_server_url(url: str) -> tuple[str, str, int]:
    """``simspark://host:port`` -> ("simspark", host, port); ValueError for anything else."""
    parsed = urlparse(url)
    if parsed.scheme not in SERVER_SCHEMES:
        raise ValueError(f"server URL {url!r} must start with simspark:// or mujoco://")
    try:
        port = parsed.port
    except ValueError:
        raise ValueError(f"server URL {url!r} has a bad port") from None
    if not parsed.hostname or not port:
        raise ValueError(f"server URL {url!r} must name a host and a port")
    return parsed.scheme, parsed.hostname, port
