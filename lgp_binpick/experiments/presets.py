"""Presets: named, documented configurations of the loop, readable as data.

A preset is a partial nested config (the layout of :meth:`PipelineConfig.to_dict
<lgp_binpick.loop.config.PipelineConfig.to_dict>`): the fields it sets, nothing else. Each lives in a file
``lgp_binpick/experiments/presets/NAME.toml`` with a one-line ``summary``, a ``why`` (what it sets, and the
measurement that justifies it, with the run it comes from) and a ``[config...]`` table of values::

    summary = "joint actions may run in two waves (staggered), not only all arms at once"
    why = "..."
    [config.task.action_space]
    stagger = true

One more is built in: ``default``, the library's own configuration (``PipelineConfig().to_dict()``, every
field), which resets whatever came before it.

Presets compose: :func:`resolve_config` applies them in order onto a base config (a later one wins where two set
the same field), then the overrides (dotted paths, values as strings parsed to the field's type, e.g.
``{"task.policy": "distance"}``), which win over every preset. ``lgp-binpick experiment NAME --preset paper
--set task.failed_radius=0.02`` and ``lgp-binpick clear --preset P --set K=V`` do exactly this;
``--list-presets`` prints every preset's values. A policy name with presets after it, ``quality/stagger/tilt``,
is the policy with those presets applied in order (:func:`split_policy`), as the experiments' arms are
named.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

from lgp_binpick.errors import InvalidInputError, UnknownNameError

#: the folder of the preset files (installed with the package)
PRESETS_DIR = Path(__file__).parent / "presets"

#: the built-in preset of the library's own configuration
DEFAULT = "default"


@dataclass(frozen=True)
class Preset:
    """A named partial configuration of the loop.

    Attributes:
        name: its name (``--preset NAME``; the file's stem).
        summary: what it sets, one line (``lgp-binpick experiment --help`` lists it).
        why: what it sets and the measurement behind it (``docs/presets.md`` has them all).
        values: the partial nested config it sets (:meth:`PipelineConfig.to_dict`'s layout), e.g.
            ``{"task": {"action_space": {"stagger": True}}}``.
    """

    name: str
    summary: str
    why: str
    values: Mapping[str, Any] = field(default_factory=dict)

    def paths(self) -> dict[str, Any]:
        """The values it sets by dotted path, e.g. ``{"task.action_space.stagger": True}``."""
        return flatten(self.values)


def flatten(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested dict as ``{dotted path: value}`` (a dict value is a sub-config, anything else a field)."""
    out: dict[str, Any] = {}
    for k, v in values.items():
        if isinstance(v, Mapping):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[prefix + str(k)] = v
    return out


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with the values of ``over`` set in it, nested dicts merged key by key (``over`` wins)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def _config_class():
    from lgp_binpick.loop.config import PipelineConfig

    return PipelineConfig


def read_preset(path: Path) -> Preset:
    """The preset of file ``path`` (its name the file's stem); its values are checked where applied
    (:func:`apply`).

    Raises:
        InvalidInputError: not TOML, or not a ``summary``, a ``why`` and a ``[config]`` table.
    """
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise InvalidInputError(f"preset file {path}: not valid TOML ({exc})") from exc
    unknown = sorted(set(data) - {"summary", "why", "config"})
    if unknown or not isinstance(data.get("summary"), str) or not isinstance(data.get("config", {}), dict):
        raise InvalidInputError(f"preset file {path}: expected a string `summary`, a string `why` and a "
                                f"[config] table, got keys {sorted(data)}")
    return Preset(path.stem, data["summary"].strip(), str(data.get("why", "")).strip(), data.get("config", {}))


#: the built-in ``default`` preset's summary and why (its values are the library's, read when first used)
_DEFAULT_TEXT = ("the library's own configuration (PipelineConfig()): every field at its default",
                 "Every field of the loop's config at the library's default, so that it resets what came before "
                 "it (the experiment command's oracle grasps included).")


@cache
def _file_presets() -> dict[str, Preset]:
    out = {}
    for path in sorted(PRESETS_DIR.glob("*.toml")):
        if path.stem == DEFAULT:
            raise InvalidInputError(f"preset file {path}: {DEFAULT!r} is the built-in preset, name the file otherwise")
        out[path.stem] = read_preset(path)
    return out


@cache
def _default() -> Preset:
    return Preset(DEFAULT, *_DEFAULT_TEXT, _config_class()().to_dict())


def preset_names() -> tuple[str, ...]:
    """The names of the presets: ``default`` first, then the files' in alphabetical order."""
    return (DEFAULT, *_file_presets())


def summaries() -> dict[str, str]:
    """Each preset's one-line summary by name (without importing the loop's config)."""
    return {DEFAULT: _DEFAULT_TEXT[0], **{n: p.summary for n, p in _file_presets().items()}}


def presets() -> dict[str, Preset]:
    """Every preset by name (:func:`preset_names`' order)."""
    return {n: load_preset(n) for n in preset_names()}


def load_preset(name: str) -> Preset:
    """The preset ``name``.

    Raises:
        UnknownNameError: no preset of that name (lists the valid ones).
    """
    if name == DEFAULT:
        return _default()
    known = _file_presets()
    if name not in known:
        raise UnknownNameError("preset", name, preset_names())
    return known[name]


def apply_preset(config, name: str):
    """``config`` (a :class:`~lgp_binpick.loop.config.PipelineConfig`) with the values of preset ``name`` set.

    Raises:
        UnknownNameError: an unknown preset.
        InvalidInputError: the preset sets a key the config does not have, or a value it does not take
            (named, with the preset).
    """
    return apply(config, load_preset(name))


def apply(config, preset: Preset):
    """``config`` with the values of ``preset`` set (:func:`merge` of the two as data, then
    :meth:`~lgp_binpick.loop.config.PipelineConfig.from_dict`, which validates every field).

    Raises:
        InvalidInputError: the preset sets a key the config does not have (named, with the valid keys), or a
            value it does not take (named by its path); the message names the preset.
    """
    try:
        return type(config).from_dict(merge(config.to_dict(), preset.values))
    except InvalidInputError as exc:
        raise InvalidInputError(f"preset {preset.name!r}: {exc}") from exc


def resolve_config(presets: Sequence[str] = (), overrides: Mapping[str, Any] | None = None, base=None):
    """The config of ``base`` (default: the library's, ``PipelineConfig()``) with the presets applied in
    order, then the overrides (dotted paths, :meth:`~lgp_binpick.loop.config.PipelineConfig.with_overrides`).

    Args:
        presets: preset names, applied in order (a later one wins where two set a field).
        overrides: ``{dotted path: value}``, a string value parsed to the field's type; they win over every
            preset.
        base: the config to start from.

    Raises:
        UnknownNameError: an unknown preset (lists the valid ones).
        InvalidInputError: an unknown config path or a bad value (named, with the valid paths or the type).
    """
    config = _config_class()() if base is None else base
    for name in presets:
        config = apply_preset(config, name)
    return config.with_overrides(dict(overrides or {}))


def split_policy(name: str) -> tuple[str, tuple[str, ...]]:
    """``policy/preset/...`` as (policy, presets): ``quality/stagger/tilt`` -> ``("quality", ("stagger", "tilt"))``.

    Raises:
        UnknownNameError: a name after the policy that is not a preset (lists the presets).
    """
    base, *names = name.split("/")
    for n in names:
        if n not in preset_names():
            raise UnknownNameError("preset", n, preset_names())
    return base, tuple(names)


def parse_overrides(items: Iterable[str]) -> dict[str, str]:
    """``["task.policy=distance", "max_rounds=10"]`` (``--set K=V``, repeated) as ``{path: value}``; the last
    of two settings of one path wins.

    Raises:
        InvalidInputError: an item without ``=`` or with an empty path.
    """
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InvalidInputError(f"--set {item!r}: expected PATH=VALUE, e.g. task.policy=distance "
                                    f"(`lgp-binpick experiment --list-presets` shows the paths)")
        out[key.strip()] = value.strip()
    return out


def describe(name: str) -> str:
    """Preset ``name`` as text: its name and summary, its values by dotted path (JSON), and why."""
    p = load_preset(name)
    lines = [f"{p.name}: {p.summary}"]
    lines += [f"    {k} = {json.dumps(v)}" for k, v in p.paths().items()]
    if p.why:
        lines += ["", *(f"    {line}" for line in p.why.splitlines())]
    return "\n".join(lines)


#: the episode options of the command line (``clear``, ``experiment``) and the config path each sets, where
#: given (not None)
OPTION_PATHS: dict[str, str] = {"grasps": "perception.grasps", "planner": "motion.planner",
                                "executor": "execution.executor", "max_rounds": "max_rounds"}


def option_overrides(args) -> dict[str, object]:
    """The config overrides of an episode command's options (:data:`OPTION_PATHS`, ``--tilt-grasps``, and
    ``--threads``/``--dtype`` where not 1/fp32), as dotted paths (:meth:`PipelineConfig.with_overrides`)."""
    options = {path: getattr(args, opt) for opt, path in OPTION_PATHS.items() if getattr(args, opt, None) is not None}
    if getattr(args, "tilt_grasps", False):
        options["perception.tilt_grasps"] = True
    for opt, default in (("threads", 1), ("dtype", "fp32")):
        if getattr(args, opt, default) != default:
            options[f"perception.{opt}"] = getattr(args, opt)
    return options
