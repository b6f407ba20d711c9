"""The config as text: `--set section.field=value` overrides checked against the schema's annotations, and JSON.

A saved config.json loads back to the same ExperimentConfig; unknown keys are errors, never dropped.
"""
from __future__ import annotations

import dataclasses
import difflib
import json
import typing
from dataclasses import fields, is_dataclass, replace
from pathlib import Path
from typing import Literal

from mindmap.atomic import atomic_write_text
from mindmap.config import ExperimentConfig
from mindmap.errors import ConfigError


def _all_keys(cfg: ExperimentConfig) -> list[str]:
    keys = []
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        if is_dataclass(value):
            keys += [f"{f.name}.{g.name}" for g in fields(value)]
        else:
            keys.append(f.name)
    return keys


def _type_hints(obj) -> dict:
    return typing.get_type_hints(type(obj))


def parse_value(text: str, annotation, key: str):
    """Parse `text` as `annotation` (int, float, bool, str, Literal, tuple[...]); ConfigError names `key`."""
    origin = typing.get_origin(annotation)
    if origin is Literal:
        choices = typing.get_args(annotation)
        if text not in [str(c) for c in choices]:
            raise ConfigError(f"{key}={text!r}: expected one of {', '.join(map(str, choices))}")
        return next(c for c in choices if str(c) == text)
    if origin is tuple:
        args = typing.get_args(annotation)
        item_type = args[0] if args else str
        parts = [p for p in text.strip("()[] ").split(",") if p.strip()]
        if args and args[-1] is not Ellipsis and len(parts) != len(args):
            raise ConfigError(f"{key}={text!r}: expected a tuple of {len(args)} values")
        return tuple(parse_value(p.strip(), item_type, key) for p in parts)
    if annotation is bool:
        lowered = text.lower()
        if lowered in ("1", "true", "yes", "on"):
            return True
        if lowered in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{key}={text!r}: expected a bool (true/false)")
    if annotation in (int, float):
        try:
            value = annotation(text.replace("_", "")) if annotation is int else float(text)
        except ValueError:
            raise ConfigError(f"{key}={text!r}: expected {annotation.__name__}") from None
        if annotation is float and value != value:
            raise ConfigError(f"{key}={text!r}: expected a finite float")
        return value
    if annotation is str:
        return text
    raise ConfigError(f"{key}: cannot parse values of type {annotation}")


def apply_overrides(cfg: ExperimentConfig, overrides: list[str] | tuple[str, ...]) -> ExperimentConfig:
    """Apply `section.field=value` (or top-level `field=value`) strings, validated against annotations."""
    valid = _all_keys(cfg)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected section.field=value")
        key, text = item.split("=", 1)
        key = key.strip()
        if key not in valid:
            close = difflib.get_close_matches(key, valid, n=3, cutoff=0.5)
            hint = f"; did you mean {', '.join(close)}?" if close else f"; valid keys: {', '.join(valid)}"
            raise ConfigError(f"unknown config key {key!r}{hint}")
        if "." in key:
            section, name = key.split(".", 1)
            sub = getattr(cfg, section)
            value = parse_value(text.strip(), _type_hints(sub)[name], key)
            cfg = replace(cfg, **{section: replace(sub, **{name: value})})
        else:
            cfg = replace(cfg, **{key: parse_value(text.strip(), _type_hints(cfg)[key], key)})
    return cfg


def to_dict(cfg: ExperimentConfig) -> dict:
    return dataclasses.asdict(cfg)


def from_dict(data: dict) -> ExperimentConfig:
    """Inverse of to_dict; unknown keys fail like unknown overrides (no silent drops)."""
    kwargs = {}
    hints = _type_hints(ExperimentConfig())
    for key, value in data.items():
        if key not in hints:
            raise ConfigError(f"unknown config key {key!r} in JSON")
        if is_dataclass(hints[key]):
            cls = hints[key]
            sub_hints = typing.get_type_hints(cls)
            unknown = set(value) - set(sub_hints)
            if unknown:
                raise ConfigError(f"unknown config keys {sorted(unknown)} in section {key!r}")
            kwargs[key] = cls(**{k: tuple(v) if typing.get_origin(sub_hints[k]) is tuple else v
                                 for k, v in value.items()})
        else:
            kwargs[key] = value
    return ExperimentConfig(**kwargs)


def to_json(cfg: ExperimentConfig) -> str:
    return json.dumps(to_dict(cfg), indent=2, sort_keys=True)


def from_json(text: str) -> ExperimentConfig:
    return from_dict(json.loads(text))


def save_config(cfg: ExperimentConfig, directory: str | Path) -> Path:
    """Write `config.json` into `directory` atomically."""
    path = Path(directory) / "config.json"
    atomic_write_text(path, to_json(cfg))
    return path


def load_config(path: str | Path) -> ExperimentConfig:
    path = Path(path)
    return from_json((path / "config.json" if path.is_dir() else path).read_text())
