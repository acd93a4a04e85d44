"""The services a process can host, by name: their class and their settings class.

``apollo3d service <name>`` looks its name up here; ``agent`` hosts every
per-agent service of one agent in a single process (one Zenoh session), the
layout that fits 22 agents on a small machine. Nothing in a service knows
which layout it runs in.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable


@dataclass(frozen=True)
class ServiceEntry:
    name: str
    #: "agent" (one per agent), "team" (one per team) or "game" (one per game)
    scope: str
    load: Callable[[], tuple[type, type]]
    help: str


def _agent_io():
    from services.agent_io.service import AgentIOService, AgentIOSettings

    return AgentIOService, AgentIOSettings


def _localizer():
    from services.localizer.service import LocalizerService, LocalizerSettings

    return LocalizerService, LocalizerSettings


def _tracker():
    from services.tracker.service import TrackerService, TrackerSettings

    return TrackerService, TrackerSettings


def _coordinator():
    from services.coordinator.service import CoordinatorService, CoordinatorSettings

    return CoordinatorService, CoordinatorSettings


def _channel_emulator():
    from services.channel_emulator.service import ChannelEmulatorService, ChannelEmulatorSettings

    return ChannelEmulatorService, ChannelEmulatorSettings


def _observer():
    from services.coordinator.observer import ObserverService, ObserverSettings

    return ObserverService, ObserverSettings


def _mujoco_monitor():
    from services.mujoco_monitor.service import MujocoMonitorService, MujocoMonitorSettings

    return MujocoMonitorService, MujocoMonitorSettings


def _simulator():
    from services.simulator.server import SimulatorService, SimulatorSettings

    return SimulatorService, SimulatorSettings


SERVICES: dict[str, ServiceEntry] = {
    e.name: e
    for e in (
        ServiceEntry("agent_io", "agent", _agent_io, "one agent's link to the soccer server"),
        ServiceEntry("localizer", "agent", _localizer, "particle-filter self-localization"),
        ServiceEntry("tracker", "agent", _tracker, "Kalman tracking of the ball and the players"),
        ServiceEntry("coordinator", "agent", _coordinator, "decisions: behaviour and actions"),
        ServiceEntry("simulator", "game", _simulator, "the embedded SimSpark-compatible server"),
        ServiceEntry(
            "mujoco_monitor", "game", _mujoco_monitor, "rcssservermj's monitor: ground truth, trainer, kick-off"
        ),
        ServiceEntry(
            "channel_emulator", "team", _channel_emulator, "the team's say/hear channel (server rules, or a shadow)"
        ),
        ServiceEntry(
            "observer", "team", _observer, "what the team agreed on (Hero beliefs, role conflicts), from its channel"
        ),
    )
}

#: The per-agent services, in data-path order.
AGENT_SERVICES = ("agent_io", "localizer", "tracker", "coordinator")


def build(name: str, values: dict[str, Any]):
    """An instance of service ``name`` from a settings mapping (checked by shared.config.load)."""
    from shared.config import load

    entry = SERVICES[name]
    service_cls, settings_cls = entry.load()
    return service_cls(load(settings_cls, values, prefix=f"{name}."))
