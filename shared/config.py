"""Typed configuration: dataclasses filled from a TOML table and command-line overrides.

Every service takes one dataclass of settings. :func:`load` fills it from a
mapping (a TOML table) and checks every value's type, so that a bad value is a
:class:`ConfigError` naming the key, not a crash deep inside a service.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, TypeVar, Union

T = TypeVar("T")

__all__ = ["ConfigError", "ZenohSettings", "load", "load_toml", "zenoh_config", "parse_override"]


class ConfigError(ValueError):
    """A configuration value that is missing, unknown or of the wrong type."""


@dataclass
class ZenohSettings:
    """How a process joins the Zenoh network.

    ``mode`` "client" (the default: every service a client of its host's
    router), "peer" or "router". ``connect``/``listen`` are Zenoh endpoints
    such as ``tcp/127.0.0.1:7447``. Multicast scouting is always off: it would
    leave the machine's real interface and find unrelated Zenoh processes.
    """

    mode: str = "client"
    connect: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    listen: list[str] = field(default_factory=list)
    #: wait for the router instead of failing at once when it is not up (ms, -1 forever)
    connect_timeout_ms: int = 10000
    #: username/password files for Zenoh's usrpwd authentication (issue 8); empty = off
    user: str = ""
    password_file: str = ""

    def __post_init__(self) -> None:
        if self.mode not in ("client", "peer", "router"):
            raise ConfigError(f"zenoh.mode must be client, peer or router, not {self.mode!r}")


def zenoh_config(settings: ZenohSettings):
    """A ``zenoh.Config`` for these settings (imports zenoh lazily)."""
    import zenoh

    conf: dict[str, Any] = {
        "mode": settings.mode,
        "scouting": {
            "multicast": {"enabled": False},
            "gossip": {"enabled": settings.mode == "router"},
            "delay": 0,
        },
    }
    if settings.connect:
        conf["connect"] = {"endpoints": list(settings.connect)}
        if settings.mode == "client":
            conf["connect"]["timeout_ms"] = settings.connect_timeout_ms
            # Keep retrying for ever when the router goes away (a router restart).
            conf["connect"]["exit_on_failure"] = False
            # Retry from 100 ms (Zenoh's default starts at 1 s): a restarted router has its
            # clients back in about 0.3 s instead of a second or more.
            conf["connect"]["retry"] = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
    if settings.listen:
        conf["listen"] = {"endpoints": list(settings.listen)}
    if settings.user:
        password = Path(settings.password_file).read_text().strip() if settings.password_file else ""
        conf["transport"] = {"auth": {"usrpwd": {"user": settings.user, "password": password}}}
    return zenoh.Config.from_json5(json.dumps(conf))


def _check(value: Any, tp: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _check(value, inner[0], key)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
        return load(tp, value, prefix=f"{key}.")
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        return [_check(v, args[0], f"{key}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a table, got {value!r}")
        return {str(k): _check(v, args[1], f"{key}.{k}") for k, v in value.items()}
    raise ConfigError(f"{key}: unsupported setting type {tp!r}")  # pragma: no cover


def load(cls: type[T], values: Mapping[str, Any] | None, prefix: str = "") -> T:
    """An instance of dataclass ``cls`` from ``values``; unknown keys and bad types are errors."""
    values = dict(values or {})
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"unknown setting(s) {', '.join(prefix + u for u in unknown)}")
    kwargs = {k: _check(v, hints[k], prefix + k) for k, v in values.items()}
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{prefix.rstrip('.') or cls.__name__}: {exc}") from None


def load_toml(path: str | Path) -> dict[str, Any]:
    """The TOML file at ``path`` as a dictionary; ConfigError when unreadable or invalid."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"cannot read config {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid TOML in {path}: {exc}") from None


def parse_override(text: str) -> tuple[list[str], Any]:
    """``a.b=value`` -> (["a", "b"], value), the value read as TOML (bare words are strings)."""
    if "=" not in text:
        raise ConfigError(f"override {text!r} must look like key=value")
    key, raw = text.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.strip().split("."), value


def apply_overrides(values: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """``values`` with each ``key.path=value`` override set (the dict is modified and returned)."""
    for text in overrides:
        path, value = parse_override(text)
        node = values
        for part in path[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {text!r}: {part} is not a table")
        node[path[-1]] = value
    return values
